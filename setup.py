"""The one optional build step: ``OFFBOARD_MYPYC=1 pip install .`` compiles the per-sample path with mypyc.

Everything else is in pyproject.toml. Without the variable the package is pure Python (the default, and what
``pip install -e .`` gives a developer); with it, the modules below become C extensions built from the same
source, type-checked by mypy --strict on the way (docs: README "Speed"). Use a non-editable install for the
compiled build: an editable one puts the extensions beside the sources, where they shadow later edits.
"""

from __future__ import annotations

import os

from setuptools import setup

# What every ATTITUDE sample runs through, from the socket callback to the setpoint datagram, and only that:
# synchronous code (no asyncio tasks), typed end to end, no class derived from another package's (mypyc makes
# a class native, and pymavlink's MAVLink or asyncio's protocols are not: link/mavlink.py and link/transport.py
# broke compiled, one with a segfault). The supervisor, the link, the session and the CLI stay Python.
PER_SAMPLE_PATH = [
    "offboard/control/attitude_filter.py",
    "offboard/control/controller.py",
    "offboard/control/kinematics.py",
    "offboard/control/model.py",
    "offboard/control/ndo.py",
    "offboard/control/notch.py",
    "offboard/control/precontroller.py",
    "offboard/link/frames.py",
    "offboard/service/flight.py",
    "offboard/service/output.py",
    "offboard/service/reference.py",
    "offboard/service/timing.py",
    "offboard/service/vertical.py",
]


def _ext_modules() -> list[object]:
    if os.environ.get("OFFBOARD_MYPYC", "0") != "1":
        return []
    from mypyc.build import mypycify  # only then a build requirement (_build/backend.py adds it)

    return list(mypycify(PER_SAMPLE_PATH, opt_level="3", debug_level="1"))


setup(ext_modules=_ext_modules())
