# The demo's two ships (`gyro-errors demo` builds the same nodes in one process), for the
# separate executables, in real time:
#
#   roll_generator --ros-args -r __ns:=/rivkin --params-file demo.yaml
#   gyrotachometer --ros-args -r __ns:=/rivkin --params-file demo.yaml
#   roll_generator --ros-args -r __ns:=/roitenberg --params-file demo.yaml
#   gyrostabilizer --ros-args -r __ns:=/roitenberg --params-file demo.yaml
#   gyropendulum --ros-args -r __ns:=/roitenberg --params-file demo.yaml
#   gyrocompass --ros-args -r __ns:=/roitenberg --params-file demo.yaml
#   error_estimator --ros-args --params-file demo.yaml
#
# The two papers assume different rolls: Rivkin's rate form for the gyrotachometer,
# Roitenberg's angle form for the others. Each roll is declared in its namespace's `/**`
# section (only the roll generators have these parameters). The sections start with `/**`
# so that they apply below any namespace as well (`ros2 launch gyro_nodes suite.launch.py
# namespace:=ship1`).
/**/rivkin/**:
  ros__parameters:
    form: rate
    variance: 22.1e-4     # of the rate u, rad^2/s^2
    mu: 0.1
    lam: 0.8
    nu: .nan
    rate_hz: 20.0
    seed: 1

/**/roitenberg/**:
  ros__parameters:
    form: angle
    variance: 0.03
    mu: 0.1
    nu: 0.8
    lam: .nan
    rate_hz: 20.0
    seed: 2

/**/roitenberg/gyropendulum:
  ros__parameters:
    a_H: 0.006            # the paper's rounded value, so that its printed numbers apply

/**/error_estimator:
  ros__parameters:
    inputs:
      - rivkin/gyrotachometer/output
      - roitenberg/gyrostabilizer/output
      - roitenberg/gyropendulum/output
      - roitenberg/gyrocompass/output
    publish_hz: 1.0
    window_s: 600.0
    settle_s: 5.0
