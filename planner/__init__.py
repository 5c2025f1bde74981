"""Planners over the lattice of DESIGN §3: A* over stable rotations and the stable-grasp baseline."""

__all__: list[str] = []
