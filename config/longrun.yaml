# The error estimator left alone for months (the service unit gyro_nodes.service starts it):
# a new bag at every start ({time}), one file per hour, the last 20 GiB kept.
/**:
  ros__parameters:
    use_sim_time: false

error_estimator:
  ros__parameters:
    inputs: [gyrotachometer/output, gyrostabilizer/output, gyropendulum/output, gyrocompass/output]
    publish_hz: 1.0
    window_s: 600.0
    bag_path: /var/lib/gyro_nodes/bags/gyro_{time}
    bag_extra_topics: [roll/imu]
    bag_chunk_s: 1.0
    bag_max_duration_s: 3600.0
    bag_max_size_mb: 1024.0
    bag_keep_mb: 20480.0
