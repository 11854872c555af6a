algo: maddpg
env: urban_inspection_v2
exp_id: 1
seed: 2
n_timesteps: 150000
hyperparams:
  n_timesteps: 150000
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256], n_critics=2)
  n_envs: 1
  env_kwargs:
    max_steps: 1000
  learning_rate: 0.0001
  critic_learning_rate: 0.0002
  buffer_size: 200000
  batch_size: 128
  learning_starts: 5000
  tau: 0.005
  gamma: 0.99
  noise_sigma: 0.2
  actor_preactivation_penalty: 0.001
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
hyperparams_source: /work/run_v2/hyperparams/maddpg.yml [urban_inspection_v2]
env_kwargs:
  max_steps: 1000
fixed_kwargs: {}
env_kind: stacked
eval:
  eval_freq: 10000
  eval_episodes: 20
  n_eval_envs: 20
  validation_seed: 500000
warm_start: null
checkpoint_freq: 10000
save_freq: 10000
trained_agent: null
initial_num_timesteps: 0
versions:
  python: 3.11.7
  sb3-pemaddpg: 0.1.0
  stable_baselines3: 2.9.2
  rl_zoo3: 2.9.2
  torch: 2.13.0+cpu
  numpy: 2.4.6
  gymnasium: 1.4.0
  pettingzoo: 1.28.0
  supersuit: 3.11.0
git_commit: 1c132a0412c971c873d3ccd4b85033ea798e22ca
git_dirty: false
command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --algo maddpg --env
  urban_inspection_v2 -n 150000 --seed 2 -f /work/main/logs/v2_maddpg_scratch/seed_2
  --eval-freq 10000 --eval-episodes 20 --save-freq 10000 --num-threads 1
resumes:
- checkpoint: checkpoint_50000
  num_timesteps: 50000
  git_commit: 1c132a0412c971c873d3ccd4b85033ea798e22ca
  git_dirty: false
  command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --resume /work/main/logs/v2_maddpg_scratch/seed_2/maddpg/urban_inspection_v2_1
    --num-threads 1
