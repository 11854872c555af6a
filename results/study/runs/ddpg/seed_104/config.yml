algo: ddpg
env: urban_inspection_v2
exp_id: 1
seed: 104
n_timesteps: 150000
hyperparams:
  n_timesteps: 150000
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256])
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 0.0001
  buffer_size: 600000
  batch_size: 128
  learning_starts: 15000
  tau: 0.005
  gamma: 0.99
  noise_type: normal
  noise_std: 0.2
hyperparams_source: /work/wt-study/hyperparams/ddpg.yml [urban_inspection_v2]
env_kwargs:
  max_steps: 1000
fixed_kwargs: {}
env_kind: agents
eval:
  eval_freq: 10000
  eval_episodes: 20
  n_eval_envs: 20
  validation_seed: 500000
warm_start: null
checkpoint_freq: 10000
save_freq: -1
keep_checkpoints: false
trained_agent: null
initial_num_timesteps: 0
versions:
  python: 3.11.7
  sb3-pemaddpg: 0.2.0
  stable_baselines3: 2.9.2
  rl_zoo3: 2.9.2
  torch: 2.13.0+cpu
  numpy: 2.4.6
  gymnasium: 1.4.0
  pettingzoo: 1.28.0
  supersuit: 3.11.0
git_commit: fc82e752a527b15c0b275fc25def64ad60abfa9d
git_dirty: false
command: /work/venv/bin/python /work/wt-study/zoo/train.py --algo ddpg --env urban_inspection_v2
  -n 150000 --seed 104 -f /work/wt-study/logs/study/runs/base/ddpg/seed_104 --num-threads
  1 --eval-freq 10000 --eval-episodes 20
