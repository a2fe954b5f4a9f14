# One ship: one roll, the four instruments on it, and the error estimator.
#
#   roll_generator --ros-args --params-file suite.yaml
#   gyrotachometer --ros-args --params-file suite.yaml     (and the three others)
#   error_estimator --ros-args --params-file suite.yaml
#
# Parameter names are those of MODELS.md section 4; a double must be written with a
# decimal point (10.0, not 10). `.nan` means "not given" for the parameters that have an
# alternative (lam/nu; T, xi, k; Tk; n; zeta; a_H): giving one of a group makes the others
# not given.
#
# The roll is declared once, in the `/**` section: only the roll generator has these
# parameters, and the instruments and the estimator take the roll from its roll/params
# topic. Roitenberg's angle form is the right one for the stabilizer, the pendulum and the
# compass (MODELS.md 1.2); under it the gyrotachometer's error is larger than under Rivkin's
# rate form, and it needs a higher sample rate to be simulated faithfully.
#
# A real sea of several bands is `form: spectrum` with one value per component in double
# arrays (floats), e.g. two bands of 10.8 s and 3.9 s:
#     form: spectrum
#     spectrum_variance: [0.02, 0.01]
#     spectrum_mu: [0.1, 0.25]
#     spectrum_lam: [0.58, 1.6]      # or spectrum_nu
#     noise_variance: 0.0            # the IMU's noise on the published angle, rad^2
/**:
  ros__parameters:
    form: angle
    variance: 0.03        # rad^2 (rms roll about 10 deg)
    mu: 0.1               # 1/s
    nu: 0.8               # 1/s
    lam: .nan
    rate_hz: 100.0
    max_gap_s: 1.0        # instruments and estimator: a longer stamp step is a gap

roll_generator:
  ros__parameters:
    seed: -1              # -1: fresh entropy (the seed used is published in roll/params)
    frame_id: base_link
    realtime: true
    publish_clock: false

gyrotachometer:           # Rivkin 1989, gf-cm-s units
  ros__parameters:
    H: 10.2
    J0: 0.035
    c: 494.0
    b: 5.1

gyrostabilizer:           # Roitenberg 1960, kgf-m-s units
  ros__parameters:
    A: 50.0
    B: 0.04
    H: 30.0
    m: 100.0
    n: 250.0
    a: 5.0
    tau1: 0.0
    tau2: 0.0
    zeta_f: 0.0

gyropendulum:             # Roitenberg 1960; a_H .nan: the exact lP_H r / g
  ros__parameters:
    lP_H: 0.02
    x_H: 0.02
    M_H: 0.01
    E_H: 0.0
    n_H: 0.0
    a_H: .nan
    r: 3.0
    g: 9.81
    A_H: 0.0
    B_H: 0.0

gyrocompass:              # Roitenberg 1960; rho and F: a well-damped compass
  ros__parameters:
    k: 1.24e-3
    lat_deg: 60.0
    r: 2.0
    psi_deg: 45.0
    Tn: 0.5
    zeta_n: 0.2
    rho: 0.1
    F: 2.25e-3

error_estimator:
  ros__parameters:
    inputs:
      - gyrotachometer/output
      - gyrostabilizer/output
      - gyropendulum/output
      - gyrocompass/output
    publish_hz: 1.0
    window_s: 600.0
    settle_s: 5.0
    limits:
      - 'gyrostabilizer/alpha: warn_std=1.0e-3, error_std=2.0e-3'       # rad (theory 7.7e-4)
      - 'gyropendulum/alpha: warn_std=5.0e-5, error_std=1.0e-4'         # rad (theory 2.1e-5)
      - 'gyrocompass/deviation: warn_std=0.05, error_std=0.1'           # rad (theory 0.033)
