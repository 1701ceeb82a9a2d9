"""The one place that maps the /config/backend flag to a backend factory; a scenario's faults
block wraps the backend it makes (sim.faults.with_faults)."""

from __future__ import annotations

from gazeteach.keys import BACKEND, CONFIG_BACKEND, CONFIG_SESSION

BACKENDS = ("sim", "ros", "loopback")


class BackendUnavailable(RuntimeError):
    pass


def backend_from_blackboard(scenario=None, params: str | None = None):
    """Build the backend the blackboard's /config/backend names and put it on /backend."""
    import py_trees

    bb = py_trees.blackboard.Client(name="backend-factory")
    bb.register_key(CONFIG_BACKEND, access=py_trees.common.Access.READ)
    bb.register_key(BACKEND, access=py_trees.common.Access.WRITE)
    if not bb.exists(CONFIG_BACKEND):
        raise BackendUnavailable("the blackboard has no /config/backend; set it to 'sim' or 'ros'")
    bb.register_key(CONFIG_SESSION, access=py_trees.common.Access.READ)
    cfg = bb.get(CONFIG_SESSION) if bb.exists(CONFIG_SESSION) else None
    markers = cfg is not None and cfg.segment.method == "proposals"
    backend = make_backend(bb.get(CONFIG_BACKEND), scenario, params, markers=markers)
    bb.set(BACKEND, backend)
    return backend


def make_backend(flag: str, scenario=None, params: str | None = None, markers: bool = False):
    """``markers``: lay the IROS'20 ArUco markers on the sim table (--segment-method proposals)."""
    if flag == "sim":
        from sim.backend import SimBackend
        from sim.scenario import load_scenario

        sc = scenario if not isinstance(scenario, str) else load_scenario(scenario)
        if sc is None:
            sc = load_scenario("default")
        return _faulty(SimBackend(sc, markers=markers), sc)
    if flag == "loopback":  # the ROS backend's ports over the sim, in process, without rclpy
        from gazeteach.ros.params import load_params
        from sim.ros_bridge import LoopbackBackend
        from sim.scenario import load_scenario

        sc = scenario if not isinstance(scenario, str) else load_scenario(scenario)
        sc = sc if sc is not None else load_scenario("default")
        return _faulty(LoopbackBackend(sc, load_params(params)), sc)
    if flag == "ros":
        from gazeteach.ros.params import load_params

        try:
            import rclpy  # noqa: F401
        except ImportError:
            raise BackendUnavailable(
                "the ROS 2 backend needs rclpy (ROS 2 Jazzy), which is not importable here. On a ROS machine: "
                "source /opt/ros/jazzy/setup.bash, then run again; without ROS use --backend sim, or --backend "
                "loopback for the ROS backend's ports over the simulation"
            ) from None
        from gazeteach.ros.node import RosBackend

        return RosBackend(load_params(params))
    raise BackendUnavailable(f"unknown backend {flag!r}; choose one of {', '.join(BACKENDS)}")


def _faulty(backend, scenario):
    if scenario.faults is None:
        return backend
    from sim.faults import with_faults

    try:
        return with_faults(backend, scenario.faults)
    except Exception:
        backend.close()
        raise
