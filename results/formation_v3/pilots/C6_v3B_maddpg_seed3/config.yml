algo: maddpg
env: urban_inspection_v3
exp_id: 3
seed: 3
n_timesteps: 150000
hyperparams:
  n_timesteps: 150000
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256])
  n_envs: 1
  env_kwargs:
    max_steps: 1000
    leader_formation_weight: 3.0
    leader_velocity_term: false
    formation_error_observation: true
    reward_weights:
      failure_penalty: 130.0
  learning_rate: 0.0001
  critic_learning_rate: 0.0002
  buffer_size: 200000
  batch_size: 128
  learning_starts: 5000
  tau: 0.005
  gamma: 0.99
  noise_sigma: 0.2
  actor_preactivation_penalty: 0.001
  twin_critics: true
hyperparams_source: /work/wt-pilots2/hyperparams/maddpg.yml [urban_inspection_v3]
env_kwargs:
  max_steps: 1000
  leader_formation_weight: 3.0
  leader_velocity_term: false
  formation_error_observation: true
  reward_weights:
    failure_penalty: 130.0
fixed_kwargs: {}
env_kind: stacked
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
git_commit: 27d62f7422619d6a9a82c5ac4d0a0aed9f6a34c1
git_dirty: false
command: '/work/venv/bin/python zoo/train.py --algo maddpg --env urban_inspection_v3
  -n 150000 --seed 3 --eval-freq 10000 --eval-episodes 20 --num-threads 1 -f logs_c
  --env-kwargs leader_formation_weight:3.0 leader_velocity_term:False formation_error_observation:True
  reward_weights:{''failure_penalty'': 130.0}'
resumes:
- checkpoint: checkpoint_60000
  num_timesteps: 60000
  git_commit: 27d62f7422619d6a9a82c5ac4d0a0aed9f6a34c1
  git_dirty: false
  command: /work/venv/bin/python zoo/train.py --algo maddpg --env urban_inspection_v3
    --resume logs_c/maddpg/urban_inspection_v3_3 -f logs_c --num-threads 1
