# forktrack locator configuration — reference file with every key at its default
# (docs/locator-config.md documents each key; units SI). Use it as
#   forktrack locate RUN_DIR --locator-config locator.yaml
#   forktrack ros-node --locator-config locator.yaml
# or paste the keys under `locator:` in a scenario file. Only the keys you keep count: delete a
# line and that value comes from the scenario / run / defaults instead.

# --- process noise (motion model: constant acceleration + constant turn rate) ---
jerk_sigma: 1.03                 # √ white-jerk spectral density [m/s^2.5] (calibrated, docs/tuning.md)
yaw_accel_density: 0.0025        # white angular-acceleration spectral density [rad²/s³]

# --- measurement noise ---
range_sigma_m: 0.0696            # σ of one UWB range [m]
imu_accel_sigma_mps2: 0.328      # σ of body specific force x/y [m/s²] (noise + unestimated bias)
imu_yaw_sigma_rad: 0.0181        # σ of the IMU yaw [rad]
imu_gyro_sigma_radps: 0.00021    # σ of gyro z [rad/s]
flow_velocity_sigma_mps: 0.00333 # σ_0 of the flow velocity, quality-independent [m/s]
flow_yaw_rate_sigma_radps: 0.00232 # σ of the flow sensor's yaw rate [rad/s]
flow_min_quality: 59             # skip flow rows with quality below this (0..255)
flow_angular_sigma_rad: 0.001    # σ of the flow angle at quality 255 [rad] (0: σ_0 alone)
flow_quality_exponent: 1.0       # Var u = σ_0² + (σ_255 (255/q)^p h/Δt)²
flow_distance_sigma_m: 0.002     # σ of the flow sensor's height (sonar) [m]
flow_outlier_sigmas: 2.27        # flow outlier screen threshold [σ] (0: off)
flow_outlier_max_accel_mps2: 1.5 # its allowance for true motion [m/s²]
odom_speed_sigma_mps: 0.05       # σ of the wheel-odometry forward speed [m/s]
odom_yaw_rate_sigma_radps: 0.02  # σ of the wheel-odometry yaw rate [rad/s]

# --- vehicle geometry: normally taken from the scenario's vehicle section or the run's meta.json;
# uncomment only to make the filter assume a different geometry ---
# tag_z_m: 1.5                   # UWB tag height z̄ [m] (eq. 4)
# flow_lever_arm_m: [0.0, 1.0]   # flow camera, body frame x forward, y left [m]
# tag_lever_arm_m: [0.0, 0.0]    # UWB tag, body frame [m] (ranges from p + R(θ)ᵀ l)
# imu_lever_arm_m: [0.0, 0.0]    # IMU, body frame [m] (centripetal −ω² r on the accelerometer)

# --- initial uncertainty (after the first multilateration fix) ---
init_velocity_sigma_mps: 2.0     # [m/s]
init_accel_sigma_mps2: 1.0       # [m/s²]
init_yaw_rate_sigma_radps: 0.5   # [rad/s]

# --- iterated update (paper §5) ---
max_iter: 50                     # iteration limit
tol: 0.0001                      # stop when the cost falls by less than this fraction
unknown_anchor: error            # error | skip: a range to an anchor that is not listed

# --- common range offset b (only with `locate --estimate-range-bias`) ---
range_bias_sigma_m: 0.3          # prior σ of b [m]
range_bias_rw_density: 0.0001    # random-walk spectral density of b [m²/s]; 0: constant

# --- IMU biases (docs/imu-bias.md): accelerometer b_ax, b_ay, gyro b_ω, IMU yaw drift δψ ---
estimate_imu_bias: false         # estimate them (configurations with the IMU)
init_accel_bias_sigma_mps2: 0.15 # prior σ of b_ax, b_ay [m/s²]
init_gyro_bias_sigma_radps: 0.005  # prior σ of b_ω [rad/s]
init_imu_yaw_error_sigma_rad: 0.02 # prior σ of δψ [rad]
accel_bias_rw_density: 1.0e-6    # random-walk density of b_ax, b_ay [m²/s⁵]
gyro_bias_rw_density: 1.0e-10    # random-walk density of b_ω [rad²/s³]
imu_yaw_error_rw_density: 1.0e-9 # white drift density of δψ [rad²/s]

# --- anchor offsets (docs/anchor-offsets.md): the range error's correlated part, one state per anchor ---
estimate_anchor_offsets: false   # estimate them (leave-one-out becomes the gate; not with the smoother)
anchor_offset_white_sigma_m: 0.04  # σ of a range's white error with them (replaces range_sigma_m) [m]
anchor_offset_sigma_m: 0.056     # stationary σ_o of each offset [m]
anchor_offset_length_m: 0.053    # its correlation length ℓ in the tag–anchor distance [m]

# --- robust UWB strategies (configurations <sensors>+gate|loo|huber|cauchy|cls|nlos; docs/nlos.md) ---
robust:
  gate_probability: 0.99989      # χ²₁ quantile of the per-range innovation gate
  loo_probability: 0.99667       # χ²₁ quantile of the leave-one-anchor-out test
  loo_min_ranges: 4              # leave-one-out only with at least this many ranges
  huber_k: 2.38                  # Huber threshold [σ]
  cauchy_c: 2.385                # Cauchy scale [σ]
  hard_reject_probability: 0.5   # reject a range with classifier P(NLOS-hard) ≥ this
  soft_var_scale: 4.0            # variance factor of a certain NLOS-soft range
  hard_var_scale: 100.0          # variance factor of a certain, not rejected NLOS-hard range
  reopen_cycles: 3               # failing cycles before a lost track is re-opened
