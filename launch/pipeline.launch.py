"""player → ukf (→ stitcher) in a ROS 2 workspace, mirroring ``ukf-orientation run``.

    ros2 launch ukf_orientation pipeline.launch.py data_root:=/path/to/ese650 set:=1 \
        rate:=1.0 out:=/tmp/ukf_run

Starts the three console scripts as separate processes (like ``run --processes``); the
player and the ukf node read the sensor profile ``profile_file`` (default
``config/ese650.yaml``: the data root holds ESE650 recordings; ``config/ukf.yaml`` holds
the generic defaults) and the calibration it names (the ese650 profile's: the board's
``config/ese650_calibration.yaml``), unless ``calibration_file:=FILE`` (or
``calibration_file:=datasheet``) names another for both; the stitcher
(``stitcher:=false`` to leave it out) writes ``<out>/panorama.png`` when it shuts down. Everything stops when the player has replayed the
set: the player follows the ukf's ``orientation`` (its ``follow_topic``) and the
stitcher's ``camera/orientation`` (``follow_camera_topic``) and exits only once the filter
has processed the last sample and the stitcher the last frame, also at ``rate:=0.0``. Unlike ``run``, nothing records ``orientation`` to CSV here: record the topic with
``ros2 bag record /orientation`` or use ``ukf-orientation run``. Numbers must be written as
YAML numbers of the right type (``rate:=1.0``, not ``rate:=1``).

``out`` is created when it does not exist. A node that exits while the replay runs (a bad
parameter or file: its own error line says which) ends the whole launch, with one line
naming the node and its exit code, instead of leaving half a pipeline running.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction,
                            RegisterEventHandler)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitution import Substitution
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node


class _CalibrationFile(Substitution):
    """``calibration_file:=`` when given (a file, a bare name of the package's config
    folders, or ``datasheet``), else the ``calibration_file`` of ``node``'s section of the
    ``profile_file`` (the ese650 profile's: ese650_calibration.yaml), else '' (none): the
    launch argument left empty does not override what the profile names."""

    def __init__(self, node: str):
        super().__init__()
        self._node = node

    def describe(self) -> str:
        return f"calibration_file of {self._node} (the launch argument, else the profile's)"

    def perform(self, context) -> str:
        given = LaunchConfiguration('calibration_file').perform(context)
        if given:
            return given
        import yaml

        try:
            with open(LaunchConfiguration('profile_file').perform(context)) as fh:
                data = yaml.safe_load(fh)
        except (OSError, yaml.YAMLError):
            return ''                   # the nodes say what is wrong with the profile
        section = data.get(self._node) if isinstance(data, dict) else None
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        value = params.get('calibration_file') if isinstance(params, dict) else None
        return value if isinstance(value, str) else ''


def _make_out_folder(context):
    """``out``, created if missing (the stitcher refuses an output_path whose folder does
    not exist, and ended at start with the launch going on without it)."""
    out = LaunchConfiguration('out').perform(context)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        # launch ends with one line: "Caught exception in launch ...: <this>"
        raise RuntimeError(f"pipeline: cannot create the out folder {out!r}: "
                           f"{exc.strerror}") from None
    return []


def _on_exit(who: str):
    """When ``who`` exits: the player's normal end stops the others; any other exit before
    the launch is shutting down (a node that died at start or on the way) stops everything,
    with one line saying which node and why."""
    def handle(event, context):
        if context.is_shutdown:
            return None                 # stopped by the launch itself
        if who == 'player' and event.returncode == 0:
            return [EmitEvent(event=Shutdown(reason='player finished'))]
        why = (f'pipeline stopped: {who} exited with code {event.returncode} before the '
               f'replay had finished (its error line is above)')
        return [LogInfo(msg=why), EmitEvent(event=Shutdown(reason=why))]
    return handle


def generate_launch_description():
    share = get_package_share_directory('ukf_orientation')
    data_root = LaunchConfiguration('data_root')
    set_number = LaunchConfiguration('set')
    rate = LaunchConfiguration('rate')
    out = LaunchConfiguration('out')
    use_sim_time = LaunchConfiguration('use_sim_time')

    profile_file = LaunchConfiguration('profile_file')

    def player(with_stitcher: bool):
        # With the stitcher: wait for its camera subscription too, so that it gets the
        # first frames. The player follows the ukf's `orientation` (its follow_topic) and
        # exits only once the filter has processed the last sample, at any rate.
        return Node(
            package='ukf_orientation', executable='player', name='player', output='screen',
            condition=(IfCondition if with_stitcher else UnlessCondition)(
                LaunchConfiguration('stitcher')),
            parameters=[profile_file, {
                'data_root': data_root,
                'set': set_number,
                'rate': rate,
                'wait_for_subscribers': 1,
                'wait_topics': ['camera/image_raw'] if with_stitcher else [''],
                'calibration_file': _CalibrationFile('player'),
                'rest_bias': LaunchConfiguration('rest_bias'),
            }])
    players = [player(True), player(False)]
    ukf = Node(
        package='ukf_orientation', executable='ukf', name='ukf', output='screen',
        parameters=[profile_file, {'use_sim_time': use_sim_time,
                                   'calibration_file': _CalibrationFile('ukf')}])
    stitcher = Node(
        package='ukf_orientation', executable='stitcher', name='stitcher', output='screen',
        condition=IfCondition(LaunchConfiguration('stitcher')),
        parameters=[{'output_path': PathJoinSubstitution([out, 'panorama.png']),
                     'use_sim_time': use_sim_time}])

    return LaunchDescription([
        DeclareLaunchArgument('data_root', description='ESE 650 data root (imu/, vicon/, cam/)'),
        DeclareLaunchArgument('set', default_value='1', description='set number'),
        DeclareLaunchArgument('profile_file',
                              default_value=os.path.join(share, 'config', 'ese650.yaml'),
                              description='sensor profile (ROS 2 parameters file) for the '
                                          'player and the ukf node'),
        DeclareLaunchArgument('calibration_file', default_value='',
                              description='calibration YAML for the player and the ukf node '
                                          '(as estimate --calibration); empty: the one the '
                                          "profile names (ese650: the board's "
                                          "ese650_calibration.yaml); 'datasheet': datasheet "
                                          'scales + rest biases'),
        DeclareLaunchArgument('rest_bias', default_value='gyro',
                              description='with a calibration file: biases re-measured at '
                                          'rest (gyro, all, none), as --rest-bias'),
        DeclareLaunchArgument('rate', default_value='1.0',
                              description='replay speed (1.0 real time, 0.0 as fast as possible)'),
        DeclareLaunchArgument('out', default_value='.', description='folder for panorama.png'),
        DeclareLaunchArgument('stitcher', default_value='true', description='start the stitcher'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description="ukf and stitcher follow the player's /clock"),
        OpaqueFunction(function=_make_out_folder),
        # The consumers first, so they are matched when the player starts (it also waits,
        # at rate 0 for as long as they take to start: its wait_timeout).
        ukf,
        stitcher,
        *players,
        *[RegisterEventHandler(OnProcessExit(target_action=p, on_exit=_on_exit('player')))
          for p in players],
        RegisterEventHandler(OnProcessExit(target_action=ukf, on_exit=_on_exit('ukf'))),
        RegisterEventHandler(OnProcessExit(target_action=stitcher,
                                           on_exit=_on_exit('stitcher'))),
    ])
