"""``python -m sim.ros_bridge``: the bridge node (node.py)."""

from .node import main

raise SystemExit(main())
