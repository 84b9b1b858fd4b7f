# rl-zoo3 hyperparameters for ttd-gym's environments (python -m rl_zoo3.train --conf-file <this file>).
# Keys are environment ids; each entry is rl-zoo3's format (n_timesteps, policy, n_envs, then the
# algorithm's own arguments). Sized for the MPC in the loop (tens of env steps per second per core):
# budgets are small here; raise n_timesteps for a real run. See docs/agents.md.
ttd_gym/CrowdWalk-v0:
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_envs: 2
  n_steps: 1024
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"

# Training across the paper's grid (a random condition and a training crowd every episode).
# results/rl's experiment used these values with a collision weight of 50
# (rl-zoo3: --env-kwargs 'reward_weights:dict(collision=50)'; ttd-gym train: --reward-weights).
ttd_gym/CrowdWalkGrid-v0:
  n_timesteps: !!float 5e6
  policy: MlpPolicy
  n_envs: 2
  n_steps: 1024
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"
