adaptive_noise: true
batch_size: 512
buffer_size: 20000
critic_learning_rate: 0.00010621348742776375
env_kwargs:
  max_steps: 200
gamma: 0.952587831957503
learning_rate: 0.00043851702560851274
learning_starts: 128
n_envs: 1
n_timesteps: 500000
noise_sigma: 0.33628728915505457
noise_sigma_max: 0.9434369580609714
noise_sigma_min: 0.02807331320325569
noise_sigma_step: 0.03692248545541433
per_alpha: 0.2513179970790275
per_beta: 0.753977695496016
policy: AttentionPolicy
policy_kwargs:
  embed_dim: 128
  n_heads: 8
  net_arch:
  - 256
  - 256
prioritized_replay: true
tau: 0.0014620834291169027
td_aggregation: mean
