# Locator parameters chosen by `forktrack tune` (optuna TPE) on tuning seeds only.
# scenarios: scenario-a, scenario-b; configurations: uwb+imu+flow, uwb+imu+flow+nlos
# tuning seeds [1, 2, 3, 4] x 1 replays, 40 trials, sampler seed 0; reserved (never tuned on): [2019]
# tuning MAE 0.1447 m (defaults 0.1536 m); held-out seed 2019 x 20 replays: 0.1307 m (defaults 0.1392 m)
locator:
  flow_min_quality: 43
  flow_velocity_sigma_mps: 0.052643722487776684
  flow_yaw_rate_sigma_radps: 0.011709149833112026
  imu_accel_sigma_mps2: 0.5185654978931942
  imu_gyro_sigma_radps: 0.0008866440685418323
  imu_yaw_sigma_rad: 0.004407631671086265
  jerk_sigma: 0.11252505659048694
  range_sigma_m: 0.0556323633856797
  robust:
    gate_probability: 0.9978392807960416
    huber_k: 2.2955000838418242
    loo_probability: 0.9987123865666035
    reopen_cycles: 10
