# MADDPG (Lowe et al. 2017), the paper's baseline: uniform replay, fixed Gaussian noise sigma 0.2, MLP critics
# on the joint observations and actions. The paper's networks, learning rates and budget (see pemaddpg.yml).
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
