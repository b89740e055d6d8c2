# Locator parameters chosen by `forktrack tune` (optuna TPE) on tuning seeds only.
# scenarios: scenario-a, scenario-b; configurations: uwb+imu+flow, uwb+imu+flow+nlos
# tuning seeds [1, 2, 3, 4, 5, 6] x 1 replays, 100 trials, objective relative, sampler seed 0; reserved (never tuned on): [7, 2019]
# tuning MAE 0.1289 m (defaults 0.1272 m); held-out seed 7 x 30 replays: 0.1184 m (defaults 0.1149 m)
locator:
  flow_min_quality: 16
  flow_outlier_sigmas: 4.017965075199802
  flow_velocity_sigma_mps: 0.014994926501621403
  imu_accel_sigma_mps2: 0.38013379766248295
  imu_yaw_sigma_rad: 0.016300259677806968
  jerk_sigma: 0.20280306158826586
  range_sigma_m: 0.031914024249404885
  robust:
    gate_probability: 0.9953267551044473
    huber_k: 3.3693384518629954
    loo_probability: 0.9994844342474304
    reopen_cycles: 7
