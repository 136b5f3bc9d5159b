"""coopcarry: a MuJoCo testbed for one-degree-of-freedom human-robot cooperative carrying.

Pure cores (no MuJoCo): :mod:`~coopcarry.trajectory`, :mod:`~coopcarry.impedance`,
:mod:`~coopcarry.admittance`, :mod:`~coopcarry.controller`, :mod:`~coopcarry.human`,
:mod:`~coopcarry.filters`, :mod:`~coopcarry.metrics`, :mod:`~coopcarry.scenario`.
MuJoCo/Rerun shell: :mod:`~coopcarry.scene`, :mod:`~coopcarry.simulation`,
:mod:`~coopcarry.recording`, :mod:`~coopcarry.rrd`, :mod:`~coopcarry.runner`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("coopcarry")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.1.0+src"
