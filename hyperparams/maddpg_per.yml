# Ablation: MADDPG + prioritized replay (the algo fixes prioritized_replay=True). Otherwise maddpg.yml.
urban_inspection_v0:
  n_timesteps: 500000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 1.0e-4
  critic_learning_rate: 2.0e-4
  buffer_size: 20000
  batch_size: 128
  learning_starts: 128
  tau: 0.005
  gamma: 0.95
  noise_sigma: 0.2

# Task v1: as maddpg.yml's v1 entry (gamma 0.99 for every algorithm of a comparison, 200 000-transition buffer,
# 5 000-step random warm-up, actor pre-activation penalty 1e-3, twin critics with delayed actor updates).
urban_inspection_v1: &urban_inspection_v1
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 1.0e-4
  critic_learning_rate: 2.0e-4
  buffer_size: 200000
  batch_size: 128
  learning_starts: 5000
  tau: 0.005
  gamma: 0.99
  noise_sigma: 0.2
  actor_preactivation_penalty: 1.0e-3
  twin_critics: true

# Task v2 (v1 with the speed command and the closing formation cost built in): v1's entry with the
# from-scratch study's budget of 150 000 steps (results/learning_v1/README.md).
urban_inspection_v2:
  <<: *urban_inspection_v1
  n_timesteps: 150000

# Task v3 (v2 with the followers' reward reshaped, urban_uav.urban_inspection_v3): v2's entry, copied (it has
# no anchor).
urban_inspection_v3:
  <<: *urban_inspection_v1
  n_timesteps: 150000

default:
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  n_envs: 1
  learning_rate: 1.0e-4
  critic_learning_rate: 2.0e-4
  buffer_size: 20000
  batch_size: 128
  learning_starts: 128
  tau: 0.005
  gamma: 0.95
  noise_sigma: 0.2
