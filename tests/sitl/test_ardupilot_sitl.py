"""`offboard run` / `identify` on a real ArduCopter SITL. Run only where one is named; skipped otherwise:

    ARDUPILOT_SITL_URL=udpin:127.0.0.1:14540 ARDUPILOT_SITL_GCS_URL=udpin:127.0.0.1:14550 python3 -m pytest -m sitl

(SERIAL1 udpclient 127.0.0.1:14540, SERIAL0 → 14550.) The cases are in tests/sitl/cases.py, the same on PX4.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.service.conftest import Service
from tests.sitl import cases
from tests.sitl.conftest import Gcs

pytestmark = pytest.mark.sitl


def test_ardupilot_handshake_and_configuration_check(ardupilot: Gcs, services: Callable[..., Service]) -> None:
    cases.handshake_and_configuration_check(ardupilot, services)


def test_ardupilot_rates_steps_on_three_axes_and_sigint_hand_back(
    ardupilot: Gcs, services: Callable[..., Service], tmp_path: Path
) -> None:
    cases.steps_and_sigint_hand_back(ardupilot, services, tmp_path)


def test_ardupilot_attitude_steps_and_kill_9_levels_on_ardupilots_own(
    ardupilot: Gcs, services: Callable[..., Service], tmp_path: Path
) -> None:
    cases.attitude_steps_and_kill_9(ardupilot, services, tmp_path)


def test_ardupilot_identify_then_fly_its_file(ardupilot: Gcs, services: Callable[..., Service], tmp_path: Path) -> None:
    cases.identify_then_fly_its_file(ardupilot, services, tmp_path)


def test_ardupilot_parameters_through_its_routing_with_mavproxy(
    services: Callable[..., Service], tmp_path: Path
) -> None:
    cases.parameters_through_routing_with_mavproxy(services, tmp_path, "ardupilot")
