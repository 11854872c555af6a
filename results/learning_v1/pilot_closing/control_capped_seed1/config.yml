algo: pemaddpg
env: urban_inspection_v1
exp_id: 1
seed: 1
n_timesteps: 150000
hyperparams:
  n_timesteps: 100000
  policy: AttentionPolicy
  policy_kwargs: dict(net_arch=[256, 256], n_critics=2)
  n_envs: 1
  env_kwargs:
    max_steps: 1000
    speed_control: speed
  learning_rate: 0.0001
  critic_learning_rate: 0.0002
  buffer_size: 200000
  batch_size: 128
  learning_starts: 5000
  tau: 0.005
  gamma: 0.99
  noise_sigma: 0.2
  noise_sigma_min: 0.02
  noise_sigma_max: 0.5
  noise_sigma_step: 0.02
  actor_preactivation_penalty: 0.001
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
hyperparams_source: /work/run_speed/hyperparams/pemaddpg.yml [urban_inspection_v1]
env_kwargs:
  max_steps: 1000
  speed_control: speed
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
git_commit: 93274117a48966e285bfad3653866d6113268333
git_dirty: false
command: /root/.pyenv/versions/3.11.7/bin/python /work/run_speed/zoo/train.py --algo
  pemaddpg --env urban_inspection_v1 -n 150000 --seed 1 -f /work/main/logs/study_speed_150k/runs/base/pemaddpg/seed_1
  --num-threads 1 --env-kwargs speed_control:'speed' --eval-freq 10000 --eval-episodes
  20 --save-freq 10000
resumes:
- checkpoint: checkpoint_9322
  num_timesteps: 9322
  git_commit: 93274117a48966e285bfad3653866d6113268333
  git_dirty: false
  command: /root/.pyenv/versions/3.11.7/bin/python /work/run_speed/zoo/train.py --resume
    /work/main/logs/study_speed_150k/runs/base/pemaddpg/seed_1/pemaddpg/urban_inspection_v1_1
    --num-threads 1
- checkpoint: checkpoint_20078
  num_timesteps: 20078
  git_commit: 07d9d1a419437c0023b13a9337391357cacf7d3f
  git_dirty: false
  command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --resume /work/main/logs/study_speed_150k/runs/base/pemaddpg/seed_1/pemaddpg/urban_inspection_v1_1
    --num-threads 1
- checkpoint: checkpoint_25548
  num_timesteps: 25548
  git_commit: 2c3a182c6d7bd27b237539bf28791792883b3c73
  git_dirty: false
  command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --resume /work/main/logs/study_speed_150k/runs/base/pemaddpg/seed_1/pemaddpg/urban_inspection_v1_1
    --num-threads 1
- checkpoint: checkpoint_39345
  num_timesteps: 39345
  git_commit: 1c132a0412c971c873d3ccd4b85033ea798e22ca
  git_dirty: false
  command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --resume /work/main/logs/study_speed_150k/runs/base/pemaddpg/seed_1/pemaddpg/urban_inspection_v1_1
    --num-threads 1
- checkpoint: checkpoint_40000
  num_timesteps: 40000
  git_commit: 1c132a0412c971c873d3ccd4b85033ea798e22ca
  git_dirty: false
  command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --resume /work/main/logs/study_speed_150k/runs/base/pemaddpg/seed_1/pemaddpg/urban_inspection_v1_1
    --num-threads 1
