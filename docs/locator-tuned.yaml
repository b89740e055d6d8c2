# Locator parameters chosen by `forktrack tune` (optuna TPE) on tuning seeds only.
# scenarios: scenario-a, scenario-b; configurations: uwb+nlos, uwb+imu+flow, uwb+imu+flow+nlos
# tuning seeds [1, 2, 3, 4, 5, 6] x 1 replays, 100 trials, objective relative, sampler seed 0; reserved (never tuned on): [7, 2019]
# tuning MAE 0.1640 m (defaults 0.1721 m); held-out seed 7 x 30 replays: 0.1599 m (defaults 0.1634 m)
# calibrated for consistency on replay 0 of seeds [1, 2, 3, 4, 5, 6] (not searched): flow_velocity_sigma_mps, flow_yaw_rate_sigma_radps, imu_accel_sigma_mps2, imu_gyro_sigma_radps, imu_yaw_sigma_rad, jerk_sigma, range_sigma_m, yaw_accel_density
# per degree of freedom at the result: NIS range 0.999, flow 1.000, IMU 0.556; NEES accel 1.001, vel 1.552, pos 17.72
locator:
  flow_min_quality: 59
  flow_outlier_sigmas: 2.274437386662373
  flow_velocity_sigma_mps: 0.003329403925897111
  flow_yaw_rate_sigma_radps: 0.0023160141525245138
  imu_accel_sigma_mps2: 0.328
  imu_gyro_sigma_radps: 0.00020955583870824258
  imu_yaw_sigma_rad: 0.018056526302850706
  jerk_sigma: 1.03
  range_sigma_m: 0.0696
  robust:
    gate_probability: 0.9998907213489595
    huber_k: 2.3837785234156335
    loo_probability: 0.996665013079244
    reopen_cycles: 3
  yaw_accel_density: 0.0025047329765179836
