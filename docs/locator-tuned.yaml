# Locator parameters chosen by `forktrack tune` (optuna TPE) on tuning seeds only.
# scenarios: scenario-a, scenario-b; configurations: uwb+imu+flow, uwb+imu+flow+nlos
# tuning seeds [1, 2, 3, 4, 5, 6] x 1 replays, 100 trials, objective relative, sampler seed 0; reserved (never tuned on): [7, 2019]
# tuning MAE 0.1246 m (defaults 0.1253 m); held-out seed 7 x 30 replays: 0.1129 m (defaults 0.1184 m)
# calibrated for consistency on replay 0 of seeds [1, 2, 3, 4, 5, 6] (not searched): flow_velocity_sigma_mps, flow_yaw_rate_sigma_radps, imu_accel_sigma_mps2, imu_gyro_sigma_radps, imu_yaw_sigma_rad, jerk_sigma, range_sigma_m, yaw_accel_density
# per degree of freedom at the result: NIS range 1.000, flow 1.000, IMU 0.556; NEES accel 1.002, vel 1.550, pos 17.73
locator:
  flow_min_quality: 63
  flow_outlier_sigmas: 2.647446672547035
  flow_velocity_sigma_mps: 0.003329403925897111
  flow_yaw_rate_sigma_radps: 0.0023160141525245138
  imu_accel_sigma_mps2: 0.3282440608323772
  imu_gyro_sigma_radps: 0.00020955583870824258
  imu_yaw_sigma_rad: 0.018056526302850706
  jerk_sigma: 1.0286601023263917
  range_sigma_m: 0.06956025938178526
  robust:
    gate_probability: 0.9999842882406865
    huber_k: 2.278507800562735
    loo_probability: 0.9066138741147174
    reopen_cycles: 16
  yaw_accel_density: 0.0025047329765179836
