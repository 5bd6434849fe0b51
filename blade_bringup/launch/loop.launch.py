# mypy: disable-error-code="import-not-found, import-untyped"
"""The loop on a stock ROS 2 install: ``ros2 launch blade_bringup loop.launch.py [arg:=value]``.

Four processes, each with its example parameter file from ``share/blade_bringup/params``
(``params_dir:=DIR`` takes the files of the same names from another folder):

- the plant, ``blade_sim_node``/``blade_sim`` (``plant.yaml``): it runs its ``duration`` and
  exits; then the recorder gets SIGINT first (it finalizes its file, with the parameters of the
  estimator and the LQR, still running), and when it has exited the launch stops the others;
- the estimator, ``estimator_node``/``estimator`` (``estimator.yaml``), in the three-node
  topology only;
- the LQR, ``lqr_node``/``lqr`` (``lqr.yaml``): with ``topology:=three-node`` or, the fused
  controller, ``topology:=fused`` (it runs the estimator's stream itself);
- the recorder, ``blade_recorder``/``record`` (``recorder.yaml``), unless ``record:=false``.

Arguments (``ros2 launch blade_bringup loop.launch.py --show-args``):

- ``mode``: ``lockstep`` (default) or ``realtime``, for every node;
- ``use_sim_time``: default true in lockstep, false in realtime: the estimator, the LQR and the
  recorder follow the plant's ``/clock`` (the plant is the clock: it never uses it);
- ``topology``: ``three-node`` or ``fused``; default, as ``blade loop``: three-node in lockstep,
  fused in realtime (one hop less per step keeps 1 kHz on a small machine);
- ``design_file``: the design the three loop nodes load (``blade design -o FILE.npz``); empty
  (default): each node computes the design at start-up from its design parameters (cached by
  digest);
- ``delay_steps``: the loop delay the design compensates, for the three loop nodes (default
  -1: the design file's, else 0). Realtime needs a delay-aware design: ``delay_steps:=2``;
- ``auth_key_file``: the run's loop key (``blade keygen FILE``); empty: ``$BLADE_LOOP_KEY_FILE``;
  neither: a new key for this run, in a private directory removed at the end (its path logged);
- ``record`` (default true), ``output`` (default ``loop``: a bag folder; ``NAME.mcap`` for a
  single file), ``overwrite`` (default false): the recorder and its recording.

Before any node starts, every file the launch hands a node must exist — the parameter files it
takes from ``params_dir``, ``design_file``, the key — else it ends with an error naming each
missing one (``blade_bringup.launch_checks``; launch_ros itself would only warn about a missing
parameter file and start the node on its defaults).

The launch sets what depends on these arguments: the subscriber counts the plant and the LQR
wait for before their first message (one more with the recorder; the LQR's dither, off unless
``lqr.yaml`` sets ``dither_amplitude``, waits for the recorder too), the mode, the topology, the
design, the delay, the key and the clock; the parameter files hold the rest. ``blade loop``
runs the same nodes without ``launch`` (``blade_bringup.processes``).
"""

from __future__ import annotations

import signal
from typing import Any

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    Shutdown,
)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessExit, OnShutdown
from launch.events import matches_action
from launch.events.process import SignalProcess
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from blade_bringup.launch_checks import check_files, remove_run_key, run_key


def _params_file(name: str) -> PathJoinSubstitution:
    """Parameter file ``name`` of the ``params_dir`` folder."""
    return PathJoinSubstitution([LaunchConfiguration("params_dir"), name])


def _text(argument: str) -> ParameterValue:
    """Launch argument ``argument`` as a string parameter (a path stays a string)."""
    return ParameterValue(LaunchConfiguration(argument), value_type=str)


def _before_the_nodes(context: Any) -> list[Any]:
    """Every file the arguments name exists (else the launch ends with an error naming it,
    before any node starts: launch_ros would only warn about a parameter file and run the
    node on its defaults); the run's key when none is given."""
    config = context.launch_configurations
    check_files(config)
    key = run_key(config)
    if key is None:
        return []
    config["auth_key_file"] = str(key)
    return [LogInfo(msg=f"loop key of this run: {key} (removed at the end; "
                        "auth_key_file:=KEY or $BLADE_LOOP_KEY_FILE to use your own)"),
            RegisterEventHandler(OnShutdown(on_shutdown=[OpaqueFunction(
                function=lambda _context: remove_run_key(key))]))]


def generate_launch_description() -> LaunchDescription:
    """The plant, estimator, LQR and recorder processes (see the module docstring)."""
    mode = LaunchConfiguration("mode")
    topology = LaunchConfiguration("topology")
    record = LaunchConfiguration("record")
    recorders = PythonExpression(["1 if '", record, "'.lower() in ('true', '1') else 0"])

    def subscribers(loop_peers: int) -> ParameterValue:
        """``loop_peers`` matched subscriptions, one more with the recorder."""
        return ParameterValue(PythonExpression([f"{loop_peers} + ", recorders]), value_type=int)

    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    delay_steps = ParameterValue(LaunchConfiguration("delay_steps"), value_type=int)
    arguments = [
        DeclareLaunchArgument("mode", default_value="lockstep",
                              choices=["lockstep", "realtime"],
                              description="timing mode of every node"),
        DeclareLaunchArgument(
            "use_sim_time",
            default_value=PythonExpression(["'true' if '", mode, "' == 'lockstep' else 'false'"]),
            description="estimator, lqr and recorder follow /clock (default: true in lockstep)"),
        DeclareLaunchArgument(
            "topology",
            default_value=PythonExpression(["'fused' if '", mode, "' == 'realtime' else "
                                            "'three-node'"]),
            choices=["three-node", "fused"],
            description="three-node: plant, estimator, lqr; fused: the lqr runs the estimator "
                        "(default: three-node in lockstep, fused in realtime)"),
        DeclareLaunchArgument("design_file", default_value="",
                              description="design file (.npz) of `blade design -o`; empty: "
                                          "each node computes the design"),
        DeclareLaunchArgument("delay_steps", default_value="-1",
                              description="loop delay of the design in control periods (-1: "
                                          "the design file's, else 0; realtime: 2)"),
        DeclareLaunchArgument("auth_key_file", default_value="",
                              description="the run's loop key (`blade keygen FILE`); empty: "
                                          "$BLADE_LOOP_KEY_FILE, else a new one"),
        DeclareLaunchArgument("record", default_value="true",
                              description="start the recorder"),
        DeclareLaunchArgument("output", default_value="loop",
                              description="the recording: a bag folder (NAME.mcap: one file)"),
        DeclareLaunchArgument("overwrite", default_value="false",
                              description="replace an existing output file"),
        DeclareLaunchArgument("params_dir",
                              default_value=PathJoinSubstitution(
                                  [FindPackageShare("blade_bringup"), "params"]),
                              description="folder of plant.yaml, estimator.yaml, lqr.yaml, "
                                          "recorder.yaml"),
    ]
    recorder = Node(
        package="blade_recorder", executable="record", name="blade_recorder", output="screen",
        parameters=[_params_file("recorder.yaml"),
                    {"mode": _text("mode"), "use_sim_time": use_sim_time,
                     "output": _text("output"), "auth_key_file": _text("auth_key_file"),
                     "overwrite": ParameterValue(LaunchConfiguration("overwrite"),
                                                 value_type=bool)}],
        condition=IfCondition(record),
        sigterm_timeout="30",  # finalizing a long recording takes a moment
    )
    plant = Node(
        package="blade_sim_node", executable="blade_sim", name="blade_sim", output="screen",
        parameters=[_params_file("plant.yaml"),
                    {"mode": _text("mode"), "design_file": _text("design_file"),
                     "delay_steps": delay_steps, "auth_key_file": _text("auth_key_file"),
                     "expected_subscribers": subscribers(1),  # the estimator or fused lqr
                     "expected_recorders": ParameterValue(recorders, value_type=int)}],
    )
    estimator = Node(
        package="estimator_node", executable="estimator", name="estimator", output="screen",
        condition=IfCondition(PythonExpression(["'", topology, "' == 'three-node'"])),
        parameters=[_params_file("estimator.yaml"),
                    {"mode": _text("mode"), "design_file": _text("design_file"),
                     "delay_steps": delay_steps, "auth_key_file": _text("auth_key_file"),
                     "use_sim_time": use_sim_time}],
    )
    lqr = Node(
        package="lqr_node", executable="lqr", name="lqr", output="screen",
        parameters=[_params_file("lqr.yaml"),
                    {"mode": _text("mode"), "design_file": _text("design_file"),
                     "delay_steps": delay_steps, "auth_key_file": _text("auth_key_file"),
                     "use_sim_time": use_sim_time,
                     "topology": ParameterValue(topology, value_type=str),
                     "expected_subscribers": subscribers(1),  # the plant
                     # the recorder, for the dither topic (when lqr.yaml turns the dither on)
                     "expected_dither_subscribers": ParameterValue(recorders, value_type=int)}],
    )
    # The end: the plant has run its duration (or failed). As `blade loop` does, the recorder
    # stops first, while the other nodes still answer its parameter queries.
    ending = [
        RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=[
            EmitEvent(event=SignalProcess(signal_number=signal.SIGINT,
                                          process_matcher=matches_action(recorder)))]),
            condition=IfCondition(record)),
        RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=[
            Shutdown(reason="the recorder has finished")]), condition=IfCondition(record)),
        RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=[
            Shutdown(reason="the plant has finished its run")]),
            condition=UnlessCondition(record)),
    ]
    checks = OpaqueFunction(function=_before_the_nodes)  # visited before the nodes
    return LaunchDescription([*arguments, checks, *ending, recorder, plant, estimator, lqr])
