"""The multicam graph under a full ROS 2 install (docs/ros_graph.md).

    ros2 launch multicam_bringup multicam.launch.py algorithm:=random seed:=1000 \
        frames:=1000 mode:=lockstep driver_backend:=sim out:=runs/launch

Starts the same nodes with the same parameters as ``multicam run`` (both take them from
:func:`multicam_bringup.graph.graph_nodes`): the recorder, the metrics node, three magnet
drivers (managed nodes, started unconfigured), the lifecycle manager that takes them
through configure and activate, the policy and the sim. DDS stays on this host unless
``discovery_range`` says otherwise. The launch shuts down once any core node exits:
normally the metrics node after writing its summary (it is the last node to have seen
every frame), or the sim, the policy, a driver that died or stopped the run, or the
lifecycle manager (a driver refused a transition); SIGINT then closes the recorder's
bag. Nothing keeps running after the sim is gone.
``multicam run`` additionally writes DIR/summary.json from the bag.
"""

from __future__ import annotations

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "algorithm": ("static", "static, random, q3d, c1, c2, c3 or jerk"),
    "seed": ("1000", "surgical sequence and policy seed (1000 = the test sequence)"),
    "frames": ("1000", "frames in the episode"),
    "mode": ("lockstep", "lockstep (deterministic) or realtime (30 Hz)"),
    "driver_backend": ("sim", "magnet driver backend: sim, bridge or ros2_control"),
    "driver_params": ("", "a ROS parameters YAML for the magnet drivers ('' = none)"),
    "checkpoint": ("", "checkpoint of a learned policy ('' = the shipped one)"),
    "config_file": ("", "YAML file of SceneConfig overrides"),
    "out": ("runs/launch", "output folder: bag/, metrics.json, sim_stats.json"),
    "record": ("true", "start the recorder"),
    "foxglove": ("", "port of a Foxglove live view on 127.0.0.1 ('' = none)"),
    "discovery_range": ("LOCALHOST", "ROS_AUTOMATIC_DISCOVERY_RANGE of every node"),
}


def _graph(context, *args, **kwargs):
    from multicam_bringup.graph import RunOptions, graph_nodes
    from multicam_common import topics

    def value(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    options = RunOptions(
        out_dir=value("out"),
        algorithm=value("algorithm"),
        seed=int(value("seed")),
        frames=int(value("frames")),
        mode=value("mode"),
        driver_backend=value("driver_backend"),
        checkpoint=value("checkpoint"),
        config_file=value("config_file"),
        record=value("record").lower() in ("1", "true", "yes"),
        foxglove_port=int(value("foxglove")) if value("foxglove") else None,
        driver_parameters=value("driver_params"),
    )
    options.out_dir.mkdir(parents=True, exist_ok=True)
    actions = []
    for spec in graph_nodes(options):
        node = Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            namespace=topics.NAMESPACE,
            parameters=[*([spec.params_file] if spec.params_file else []), dict(spec.parameters)],
            output="screen",
        )
        actions.append(node)
        if spec.name != "recorder":  # a core node: its exit ends the graph
            reason = "episode done" if spec.name == "metrics_node" else f"{spec.name} exited"
            done = OnProcessExit(
                target_action=node, on_exit=[EmitEvent(event=Shutdown(reason=reason))]
            )
            actions.append(RegisterEventHandler(done))
    return actions


def generate_launch_description() -> LaunchDescription:
    declared = [
        DeclareLaunchArgument(name, default_value=default, description=description)
        for name, (default, description) in ARGUMENTS.items()
    ]
    environment = SetEnvironmentVariable(
        "ROS_AUTOMATIC_DISCOVERY_RANGE", LaunchConfiguration("discovery_range")
    )
    return LaunchDescription([*declared, environment, OpaqueFunction(function=_graph)])
