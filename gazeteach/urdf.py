"""One reader of a robot's URDF as pybullet loads it, for the kinematics (gazeteach/kinematics.py)
and the simulated world (sim/world.py): its joints with their kinds and limits, and its links.
pybullet parses the file; this turns its ``getJointInfo`` tuples into named fields once."""

from __future__ import annotations

from dataclasses import dataclass

# pybullet's joint types, by the name this module gives them (pybullet.JOINT_REVOLUTE ... are 0..4)
KINDS = {0: "revolute", 1: "prismatic", 2: "spherical", 3: "planar", 4: "fixed"}


@dataclass(frozen=True)
class Joint:
    index: int  # pybullet's joint index, also the index of the link it moves
    name: str
    kind: str  # revolute | prismatic | spherical | planar | fixed
    lower: float  # rad or m; the URDF's limit
    upper: float
    max_velocity: float  # rad/s or m/s; 0 where the URDF gives none
    link: str  # the child link's name

    @property
    def movable(self) -> bool:
        return self.kind != "fixed"


def load(p, cid: int, urdf: str) -> int:
    """The robot ``urdf`` with its base fixed at the origin of base_link; pybullet's error if it
    cannot read it (each caller says what to do in its own terms)."""
    return p.loadURDF(urdf, [0, 0, 0], useFixedBase=True, physicsClientId=cid)


def joints(p, cid: int, body: int) -> list[Joint]:
    """Every joint of ``body``, in pybullet's order."""
    out = []
    for j in range(p.getNumJoints(body, physicsClientId=cid)):
        i = p.getJointInfo(body, j, physicsClientId=cid)
        out.append(Joint(i[0], i[1].decode(), KINDS.get(i[2], str(i[2])), i[8], i[9], i[11], i[12].decode()))
    return out


def links(js: list[Joint]) -> dict[str, int]:
    """Link name -> link index (the index of the joint that moves it)."""
    return {j.link: j.index for j in js}
