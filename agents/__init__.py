"""Learning agents for MicroHand-v0 and the planner as their expert.

Also home of the ``micromanip`` command line, which gathers the commands of every package.
"""

__all__: list[str] = []
