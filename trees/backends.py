"""The one place that maps the /config/backend flag to a backend factory."""
from __future__ import annotations

BACKENDS = ("sim", "ros")


class BackendUnavailable(RuntimeError):
    pass


def backend_from_blackboard(scenario=None):
    """Build the backend the blackboard's /config/backend names and put it on /backend."""
    import py_trees
    bb = py_trees.blackboard.Client(name="backend-factory")
    bb.register_key("/config/backend", access=py_trees.common.Access.READ)
    bb.register_key("/backend", access=py_trees.common.Access.WRITE)
    if not bb.exists("/config/backend"):
        raise BackendUnavailable("the blackboard has no /config/backend; set it to 'sim' or 'ros'")
    backend = make_backend(bb.get("/config/backend"), scenario)
    bb.set("/backend", backend)
    return backend


def make_backend(flag: str, scenario=None, params: str | None = None):
    if flag == "sim":
        from sim.backend import SimBackend
        from sim.scenario import load_scenario
        sc = scenario if not isinstance(scenario, str) else load_scenario(scenario)
        if sc is None:
            sc = load_scenario("default")
        return SimBackend(sc)
    if flag == "ros":
        try:
            import rclpy  # noqa: F401
        except ImportError:
            raise BackendUnavailable(
                "the ROS 2 backend needs rclpy (ROS 2 Jazzy), which is not importable here. On a ROS machine: "
                "source /opt/ros/jazzy/setup.bash, then run again; without ROS use --backend sim") from None
        raise BackendUnavailable("the ROS 2 backend (gazeteach/ros) is not built yet (issue 8); use --backend sim")
    raise BackendUnavailable(f"unknown backend {flag!r}; choose one of {', '.join(BACKENDS)}")
