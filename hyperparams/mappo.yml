# MAPPO (Yu et al. 2022) on the agents-as-envs VecEnv with agent ids and the global state: the MAPPO paper's
# main settings (value normalization, GAE 0.95, clip 0.2, entropy 0.01, lr 5e-4, ReLU [64, 64], 5 epochs,
# 2 minibatches, gradient clip 10). n_steps counts environment steps per rollout and env copy.
urban_inspection_v0:
  n_timesteps: 500000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 5.0e-4
  n_steps: 400
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.01
  max_grad_norm: 10.0
  normalize_value: true

# Task v1: the same settings (MAPPO already trains with gamma 0.99, as every algorithm of a v1 comparison).
urban_inspection_v1: &urban_inspection_v1
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 5.0e-4
  n_steps: 400
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.01
  max_grad_norm: 10.0
  normalize_value: true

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
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  n_envs: 1
  learning_rate: 5.0e-4
  n_steps: 400
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.01
  max_grad_norm: 10.0
  normalize_value: true
