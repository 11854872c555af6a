# PE-MADDPG (prioritized replay, adaptive noise, attention critic), rl-baselines3-zoo format.
# The urban task's entry holds the paper's settings: actor lr 1e-4, critic lr 2e-4, tau 0.005, gamma 0.95,
# batch 128, buffer 20 000, hidden layers [256, 256], noise sigma 0.2 adapted in [0.02, 0.5] by steps of
# 0.02, 500 episodes (= 500 000 steps at max_steps 1000).
urban_inspection_v0:
  n_timesteps: 500000
  policy: AttentionPolicy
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
  noise_sigma_min: 0.02
  noise_sigma_max: 0.5
  noise_sigma_step: 0.02

# Task v1 (the learnable version): the paper's networks, learning rates, tau, batch and noise; changed to
# learn at all on 1000-step episodes: gamma 0.99 (0.95^400 ~ 1e-9 hides the mission's end; v1's rewards
# allow up to 0.9909), a 200 000-transition buffer and a 5 000-step random warm-up (20 000 and 128 hold
# 20 and 0.1 episodes); and twin critics with delayed actor updates (MATD3, twin_critics: policy_delay 2,
# target smoothing 0.2 clipped at 0.5): with one critic neither algorithm completed a mission in 100 000 steps
# (MCR 1 % and 0 %), with two 61 % and 39 % (results/learning_v1/README.md).
urban_inspection_v1: &urban_inspection_v1
  n_timesteps: 100000
  policy: AttentionPolicy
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
  noise_sigma_min: 0.02
  noise_sigma_max: 0.5
  noise_sigma_step: 0.02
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

# Any other PettingZoo parallel env (module:factory): the same settings, shorter budget, no env kwargs.
default:
  n_timesteps: 100000
  policy: AttentionPolicy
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
  noise_sigma_min: 0.02
  noise_sigma_max: 0.5
  noise_sigma_step: 0.02
