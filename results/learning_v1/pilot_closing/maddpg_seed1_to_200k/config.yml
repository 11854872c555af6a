algo: maddpg
env: urban_inspection_v1
exp_id: 1
seed: 1
n_timesteps: 50000
hyperparams:
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256], n_critics=2)
  n_envs: 1
  env_kwargs:
    max_steps: 1000
    speed_control: speed
    formation_cost: closing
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
hyperparams_source: the trained agent's config.yml
env_kwargs:
  max_steps: 1000
  speed_control: speed
  formation_cost: closing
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
trained_agent: /work/main/logs/ext_200k/src_maddpg_s1/model.zip
initial_num_timesteps: 150000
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
git_commit: 2aaf5aa16733e5a4acff9fbaf02bcf50260f7515
git_dirty: false
command: /root/.pyenv/versions/3.11.7/bin/python zoo/train.py --algo maddpg --env
  urban_inspection_v1 -i /work/main/logs/ext_200k/src_maddpg_s1/model.zip -n 50000
  --seed 1 -f /work/main/logs/ext_200k/maddpg_seed_1 --num-threads 1 --eval-freq 10000
  --eval-episodes 20 --checkpoint-freq 10000 --save-freq 10000
