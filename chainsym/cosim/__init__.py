"""``chainsym cosim``: the fleet as MuJoCo bodies driven by chainsym's Controller.

``cosim(spec, law, out)`` builds the MuJoCo model (the bundled differential-drive template,
diffdrive.xml, one body per robot, or the user's MJCF from ``plant.mujoco.model``), runs it
with the Controller (runtime/controller.py) at the spec's dt (inputs held over each period,
``plant.mujoco.substeps`` MuJoCo steps per period), runs ``simulate`` on chainsym's own
plant over the same time for comparison, and writes a results folder like simulate's
(trajectory.npz with q, u, tau from MuJoCo and the measured slip, summary.json with a
``cosim`` section, plots), published atomically by report.results.

MuJoCo is imported here only (``pip install 'chainsym[cosim]'``); without it a BuildError
says so.
"""

from __future__ import annotations

from .run import cosim

__all__ = ["cosim"]
