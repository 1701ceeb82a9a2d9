"""ROS 2 launch file: the gazeteach supervisor on a robot, or against the simulation bridge.

    ros2 launch gazeteach/ros/launch/teach.launch.py params:=my_robot.yaml out:=runs/ros
    ros2 launch gazeteach/ros/launch/teach.launch.py sim:=true       # the PyBullet world as the robot

``python`` must be an interpreter that imports both gazeteach and rclpy (a venv made with
--system-site-packages after sourcing ROS; README, "ROS 2").
"""

import os
import sys

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration

PARAMS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "params")


def generate_launch_description():
    py, params, out = LaunchConfiguration("python"), LaunchConfiguration("params"), LaunchConfiguration("out")
    sim, scenario, sim_params = (
        LaunchConfiguration("sim"),
        LaunchConfiguration("scenario"),
        LaunchConfiguration("sim_params"),
    )
    teach = ["-m", "app", "teach", "--backend", "ros", "--out", out, "--overwrite", "--bag"]
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "python", default_value=sys.executable, description="interpreter with gazeteach and rclpy"
            ),
            DeclareLaunchArgument(
                "params",
                default_value=os.path.join(PARAMS, "gazeteach.yaml"),
                description="the robot's parameters YAML (topics, frames, QoS)",
            ),
            DeclareLaunchArgument("out", default_value="runs/ros", description="session directory"),
            DeclareLaunchArgument(
                "sim", default_value="false", description="true: run the sim bridge node as the robot"
            ),
            DeclareLaunchArgument("scenario", default_value="default", description="sim scenario for the bridge"),
            DeclareLaunchArgument(
                "sim_params",
                default_value=os.path.join(PARAMS, "sim.yaml"),
                description="parameters of the simulated robot (used when sim:=true)",
            ),
            ExecuteProcess(
                cmd=[py, "-m", "sim.ros_bridge", "--params", sim_params, "--scenario", scenario],
                condition=IfCondition(sim),
                output="screen",
                name="gazeteach_sim_bridge",
            ),
            ExecuteProcess(
                cmd=[py, *teach, "--params", sim_params],
                condition=IfCondition(sim),
                output="screen",
                name="gazeteach_supervisor",
            ),
            ExecuteProcess(
                cmd=[py, *teach, "--params", params],
                condition=UnlessCondition(sim),
                output="screen",
                name="gazeteach_supervisor",
            ),
        ]
    )
