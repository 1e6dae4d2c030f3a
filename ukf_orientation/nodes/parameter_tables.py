"""The nodes' own parameter tables: name → (default, description, (lo, hi) or None[,
read_only[, constraints]]), declared by :func:`._common.declare_table` and read by
``ukf-orientation run`` to check a parameters file before any node starts
(``commands/run.py``), by the docs' tables (docs/nodes.md, held by a test) and by
``benchmarks/write_defaults.py``. The filter's own parameters are
:data:`~ukf_orientation.core.filter.params.PARAMETER_SPECS` (core, no ROS).

Plain data: no rclpy here."""
from __future__ import annotations

from ..conversions.replay import ACCEL_VAR as _ACCEL_VAR
from ..conversions.replay import GYRO_VAR as _GYRO_VAR
from ..core.filter.stamp_resets import AFTER_REJECTED, TIME_JUMP

__all__ = ["NODE_PARAMETERS", "PLAYER_PARAMETERS", "MAT_ONLY_PARAMETERS",
           "STITCHER_PARAMETERS"]

# ---- ukf ---------------------------------------------------------------------------------
_PI = 3.141592653589793

#: The node's own parameters (besides every FilterParams field):
#: name → (default, description, (lo, hi) or None, read_only).
NODE_PARAMETERS = {
    "fixed_frame": ("odom", "frame_id of the published orientation (imu_filter_madgwick's "
                    "fixed_frame): the fixed world frame; 'odom' (REP 105) by default, as "
                    "the heading is relative without a magnetometer", None, False),
    "world_frame": ("enu", "axes of the world the orientation is expressed in, as "
                    "imu_filter_madgwick: 'enu' (REP 103: x east, y north, z up), 'ned' (x "
                    "north, y east, z down) or 'nwu', in any case; the body frame is the "
                    "IMU's in all three. Any other value is its old meaning, the frame_id: "
                    "taken as fixed_frame, with a deprecation warning", None, False),
    "use_mag": (True, "subscribe imu/mag (sensor_msgs/MagneticField, tesla, REP 145) and use "
                "it once messages arrive: absolute heading, magnetic north along +y in "
                "ENU (without messages the 6-axis filter, as with false); false: imu/mag "
                "is not subscribed", None, True),
    "declination": (0.0, "magnetic declination (rad, east positive): the published heading "
                    "is turned to true north by it while the heading is absolute "
                    "(magnetometer used); ENU yaw = magnetic yaw - declination", (-_PI, _PI),
                    False),
    "yaw_offset": (0.0, "rotation (rad) about the ENU up axis applied to the published "
                   "orientation (imu_filter_madgwick's yaw_offset): ENU yaw = filter yaw + "
                   "yaw_offset - declination", (-_PI, _PI), False),
    "mag_bias_x": (0.0, "hard iron (T, body x) subtracted from every imu/mag sample before "
                   "the filter (imu_filter_madgwick's mag_bias_x); the filter learns what is "
                   "left of it on rotation", (-0.01, 0.01), False),
    "mag_bias_y": (0.0, "hard iron (T, body y) subtracted from every imu/mag sample",
                   (-0.01, 0.01), False),
    "mag_bias_z": (0.0, "hard iron (T, body z) subtracted from every imu/mag sample",
                   (-0.01, 0.01), False),
    "use_camera": (True, "subscribe camera/registration (geometry_msgs/"
                   "PoseWithCovarianceStamped: the stitcher's registered frames, body→"
                   "panorama with the registration's variance) and fuse each as a rotation "
                   "measurement at its own stamp (late ones applied in the past and the IMU "
                   "samples since filtered again); publishes camera/map, the panorama's "
                   "rotation into the world. Without messages the filter is the IMU's, as "
                   "with false; false: camera/registration is not subscribed", None, True),
    "mag_calibration_file": ("", "magnetometer calibration YAML (`ukf-orientation "
                             "calibrate-mag`: mag_bias T, mag_soft_iron 3x3), applied to "
                             "every imu/mag sample after mag_bias_x/y/z: soft_iron (m - "
                             "mag_bias); empty: none", None, True),
    "reliable": (True, "subscribe imu/data_raw with RELIABLE QoS (keeps a rate-0 replay "
                 "lossless); a BEST_EFFORT publisher (the sensor-data QoS of most IMU "
                 "drivers) is noticed and the node re-subscribes BEST_EFFORT by itself; "
                 "false: BEST_EFFORT from the start", None, True),
    "qos_depth": (0, "history depth of the imu/data_raw subscription; 0: KEEP_ALL (a lagging "
                  "filter queues instead of dropping: lossless at rate 0, also across "
                  "processes); the publishers keep the last 10000", (0, 100000), True),
    "calibration_file": ("", "the calibration YAML the IMU's samples were calibrated with "
                         "(the player's calibration_file; a bare file name is also looked "
                         "up in the package's config folders: the ese650 profile gives "
                         "ese650_calibration.yaml): a gyro_scale_std stated there sets "
                         "gyro_scale_std (and raises max_gyro_scale_error to it), as "
                         "`ukf-orientation estimate --calibration` does; empty or "
                         "'datasheet': none", None, True),
    "reset_on_time_jump": (TIME_JUMP, "reset the filter when a stamp goes back by more than this "
                           "many seconds (a bag that loops); smaller steps back are rejected",
                           (0.0, 1.0e9), False),
    "reset_after_rejected": (AFTER_REJECTED, "reset the filter after this many consecutive samples "
                             "whose stamps do not advance (e.g. a bag shorter than "
                             "reset_on_time_jump that loops); 0: never", (0, 1000000), False),
    "warn_period": (5.0, "minimum seconds between two warnings of the same kind (throttle)",
                    (0.0, 3600.0), False),
    "diagnostics_period": (1.0, "seconds (steady clock) between two /diagnostics reports "
                           "(input rate, counters, gyro bias, attitude 1σ, a level with a "
                           "sentence); 0: none", (0.0, 3600.0), True),
}


# ---- player ------------------------------------------------------------------------------
#: Parameters of a .mat replay that a bag replay does not take (it warns when given).
MAT_ONLY_PARAMETERS = ("set", "cam_file", "vicon_file", "camera", "ground_truth",
                       "calibration_file", "rest_bias", "start", "duration", "max_samples",
                       "imu_frame", "camera_frame", "ground_truth_frame",
                       "angular_velocity_covariance", "linear_acceleration_covariance")

#: name → (default, description, (lo, hi) or None). All read-only once the node runs.
PLAYER_PARAMETERS = {
    "bag": ("", "rosbag2 bag (folder) to replay instead of .mat files (exclusive with "
            "data_root / imu_file; only rate, loop, publish_clock, qos_depth, "
            "image_qos_depth, drain_timeout and the waiting parameters apply)", None),
    "data_root": ("", "data root holding imu/imuRawN.mat, vicon/viconRotN.mat, cam/camN.mat "
                  "(used with 'set' when imu_file is empty)", None),
    "set": (1, "number N of the data set under data_root", (0, 1000000)),
    "imu_file": ("", "explicit imuRawN.mat (overrides data_root/set)", None),
    "cam_file": ("", "explicit camN.mat (with imu_file; empty: no camera)", None),
    "vicon_file": ("", "explicit viconRotN.mat (with imu_file; empty: no ground truth)", None),
    "camera": (True, "publish camera frames when the set has them", None),
    "ground_truth": (True, "publish Vicon orientations when the set has them", None),
    "calibration_file": ("", "calibration YAML (ukf_orientation.core.data.calibration), or "
                         "a bare file name of the package's config folders (the ese650 "
                         "profile gives ese650_calibration.yaml, the board's); empty or "
                         "'datasheet': datasheet scales with biases from the initial rest "
                         "period. Give the ukf node the same file (its gyro_scale_std)", None),
    "rest_bias": ("gyro", "with a calibration file, biases re-measured over the recording's "
                  "initial rest period, as the command line's --rest-bias: 'gyro' (the gyro "
                  "bias only), 'all' (the accelerometer's too, assuming the body is level), "
                  "'none' (the file as is)", None),
    "rate": (1.0, "replay speed: 1.0 real time, 5.0 five times faster, 0 as fast as the "
             "subscribers take it (one message per executor turn, after they are matched)",
             (0.0, 1000.0)),
    "loop": (False, "start again from the beginning at the end (stamps jump back)", None),
    "start": (0.0, "seconds of the recording to skip at the beginning", (0.0, 1.0e6)),
    "duration": (0.0, "seconds of the recording to replay after 'start' (0: to the end)",
                 (0.0, 1.0e6)),
    "max_samples": (0, "replay at most this many IMU samples (0: all); the other streams "
                    "stop at the last IMU stamp", (0, 100000000)),
    "imu_frame": ("imu_link", "frame_id of imu/data_raw (the body frame: x forward, y left, "
                  "z up)", None),
    "camera_frame": ("camera_optical_frame", "frame_id of camera/image_raw; an optical "
                     "frame (x right, y down, z forward) as sensor_msgs/Image requires; the "
                     "camera looks along body x", None),
    "ground_truth_frame": ("vicon", "frame_id of ground_truth/orientation: the Vicon world "
                           "frame (z up; heading differs from the ukf's world_frame)", None),
    "angular_velocity_covariance": ([_GYRO_VAR] * 3, "diagonal of the gyro covariance, "
                                    "(rad/s)², body x, y, z", None),
    "linear_acceleration_covariance": ([_ACCEL_VAR] * 3, "diagonal of the accelerometer "
                                       "covariance, (m/s²)², body x, y, z", None),
    "publish_clock": (True, "publish /clock from the recording time", None),
    "qos_depth": (10000, "KEEP_LAST depth of imu/data_raw, ground_truth/orientation and "
                  "/clock (all RELIABLE): how far a subscriber may fall behind at rate 0, beyond "
                  "its own queue, without losing a message", (1, 1000000)),
    "drain_timeout": (60.0, "at the end, wait up to this many seconds for every reliable "
                      "subscriber to acknowledge the last messages before finishing",
                      (0.0, 3600.0)),
    "image_qos_depth": (100, "KEEP_LAST depth of camera/image_raw (RELIABLE)", (1, 1000)),
    "wait_for_subscribers": (-1, "wait until imu/data_raw has this many matched subscribers "
                             "before starting (a bag: every topic of it but /clock when > 0; "
                             "its main topic with the default), at most wait_timeout; -1: 1 "
                             "(at any rate: samples sent before a filter started in another "
                             "process has matched are lost); 0: start at once", (-1, 1000)),
    "wait_topics": ([""], "more topics (names as published, e.g. camera/image_raw) that must "
                    "each have wait_for_subscribers subscribers before starting, so that "
                    "their first messages are not missed", None),
    "wait_timeout": (-1.0, "give up waiting for subscribers after this many seconds and "
                     "start anyway (with a warning); -1: 600 s at rate 0 (the consumers the "
                     "replay paces to are waited for as long as they take to start: a "
                     "filter whose kernel is not compiled yet, a machine under load), 10 s "
                     "at a rate above 0", (-1.0, 86400.0)),
    "follow_topic": ("orientation", "a geometry_msgs/QuaternionStamped output of the "
                     "consumers (the ukf node's orientation). While it has a publisher: at "
                     "rate 0 the player stays at most follow_lead seconds of stamp time ahead "
                     "of the newest stamp heard on it, and at the end (any rate) it finishes "
                     "only once that stamp has reached the last IMU sample's, so that "
                     "whatever ends the replay when the player exits (ros2 launch) ends it "
                     "after the filter has processed everything. No progress on it for "
                     "5 s: not followed any more (a warning). Empty: off", None),
    "follow_lead": (0.5, "rate 0 with follow_topic: most seconds of stamp time the "
                    "replay runs ahead of the consumers' output", (0.0, 3600.0)),
    "follow_camera_topic": ("camera/orientation", "a geometry_msgs/QuaternionStamped "
                            "output of the camera's consumer, one per frame it used, at "
                            "the frame's stamp (the stitcher's camera/orientation). While "
                            "it has a publisher: at rate 0 the replay (the IMU too) waits "
                            "before a frame while follow_camera_frames frames sent are "
                            "newer than the newest stamp heard on it, and at the end (any "
                            "rate) it finishes only once that stamp has reached the last "
                            "frame sent (or, the filter done, after 1 s without a new one: "
                            "frames skipped), so that no frame waits in a queue or is too "
                            "old for the stitcher's estimates. No progress for 5 s: not "
                            "followed any more (a warning). .mat replays only; empty: off",
                            None),
    "follow_camera_frames": (10, "rate 0 with follow_camera_topic: most camera frames sent "
                             "that its output has not reached", (1, 1000)),
}


# ---- stitcher ----------------------------------------------------------------------------
#: The stitcher's parameters: name → (default, description, (lo, hi) or None, read_only
#: [, constraints]).
STITCHER_PARAMETERS = {
    "canvas_width": (1920, "Panorama width (pixels, 360 deg of longitude).", (8, 16384), True),
    "canvas_height": (960, "Panorama height (pixels, 180 deg of latitude; 2:1 is square pixels).",
                      (4, 8192), True),
    "image_width": (320, "Expected camera image width (pixels); other sizes are counted and "
                    "skipped.", (2, 16384), True),
    "image_height": (240, "Expected camera image height (pixels).", (2, 16384), True),
    "fov_deg": (60.0, "Horizontal field of view (deg) of the pinhole camera; used when fx is 0.",
                (1.0, 170.0), True),
    "fx": (0.0, "Focal length x (pixels); 0 = from fov_deg.", (0.0, 1e6), True),
    "fy": (0.0, "Focal length y (pixels); 0 = fx.", (0.0, 1e6), True),
    "cx": (0.0, "Principal point x (pixels, pixel centres at integers); 0 = image_width/2 - 0.5.",
           (-1e5, 1e5), True),
    "cy": (0.0, "Principal point y (pixels); 0 = image_height/2 - 0.5.", (-1e5, 1e5), True),
    "camera_rpy": ([0.0, 0.0, 0.0], "Camera-to-body rotation as roll, pitch, yaw (rad, ZYX) of "
                   "the camera link (x forward) in the body frame; 0 = camera looks along body x.",
                   None, True, "three finite numbers"),
    "camera_qos": ("reliable", "Reliability of the camera subscription: reliable or best_effort "
                   "(for sensor-data publishers).", None, True, "reliable | best_effort"),
    "feather": (True, "Centre-weighted blending (else a plain mean of the frames).", None, True),
    "every_nth_frame": (1, "Stitch every Nth received frame (1 = all).", (1, 10000), False),
    "output_path": ("panorama.png", "PNG written by ~/save and at shutdown; empty = none.",
                    None, False),
    "overwrite": (False, "Replace a file at output_path that ukf_orientation did not write as a "
                  "panorama (a panorama it wrote is always replaced; a symbolic link never).",
                  None, False),
    "publish_rate": (1.0, "Rate (Hz of wall-clock time, even with use_sim_time) of publishing the "
                     "panorama when it changed; 0 = never.", (0.0, 100.0), True),
    "max_pending": (30, "Most frames waiting for their orientation (a frame waits until the "
                    "estimate after its stamp arrives, however long: this bounds the memory); the "
                    "oldest is dropped beyond.", (1, 10000), False),
    "diagnostics_period": (1.0, "Seconds (steady clock) between two /diagnostics reports (the "
                           "counters, coverage, frames dropped since the last one as WARN); 0: "
                           "none.", (0.0, 3600.0), True),
    "refine": (True, "Register each frame to the panorama composed so far (seeded by the "
               "orientation; a correction is used only when confident, and carried to the next "
               "frames): a sharp panorama from a drifting IMU, about 8 ms per 320x240 frame. "
               "false: every frame at its interpolated orientation. The orientations used go out "
               "on camera/orientation either way.", None, True),
    "orientation_buffer_size": (2000, "Orientation estimates kept for lookup (20 s at 100 Hz).",
                                (2, 10000000), True),
}
