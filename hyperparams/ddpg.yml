# Independent DDPG learners with shared parameters on the agents-as-envs VecEnv (each agent one sub-env; the
# role flag of the observation tells the agents apart). The paper's networks; SB3's DDPG has one learning
# rate for actor and critic: the paper's actor rate 1e-4. Gaussian noise sigma 0.2.
# Counts in agent transitions (SB3's view of this VecEnv): buffer_size 60 000 and learning_starts 384 are
# the MADDPG buffer's 20 000 and 128 joint steps with the default 3 agents.
urban_inspection_v0:
  n_timesteps: 500000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 1.0e-4
  buffer_size: 60000
  batch_size: 128
  learning_starts: 384
  tau: 0.005
  gamma: 0.95
  noise_type: normal
  noise_std: 0.2

# Task v1: gamma 0.99 as every algorithm of a v1 comparison; buffer 600 000 and warm-up 15 000 agent transitions
# are MADDPG's v1 200 000 and 5 000 joint steps with the default 3 agents.
urban_inspection_v1: &urban_inspection_v1
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 1.0e-4
  buffer_size: 600000
  batch_size: 128
  learning_starts: 15000
  tau: 0.005
  gamma: 0.99
  noise_type: normal
  noise_std: 0.2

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
  buffer_size: 60000
  batch_size: 128
  learning_starts: 384
  tau: 0.005
  gamma: 0.95
  noise_type: normal
  noise_std: 0.2
