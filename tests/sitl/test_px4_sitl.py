"""`offboard run` / `identify` on a real PX4 SITL (SIH). Run only where one is named; skipped, saying why, otherwise:

    PX4_SITL_URL=udpin:127.0.0.1:14540 PX4_SITL_GCS_URL=udpin:127.0.0.1:14550 python3 -m pytest -m sitl tests/sitl

The cases are in tests/sitl/cases.py (the same on ArduPilot); tolerances in tests/sitl/flights.py.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.service.conftest import Service
from tests.sitl import cases
from tests.sitl.conftest import Gcs

pytestmark = pytest.mark.sitl


def test_px4_handshake_and_configuration_check(px4: Gcs, services: Callable[..., Service]) -> None:
    cases.handshake_and_configuration_check(px4, services)


def test_px4_rates_steps_on_three_axes_and_sigint_hand_back(
    px4: Gcs, services: Callable[..., Service], tmp_path: Path
) -> None:
    cases.steps_and_sigint_hand_back(px4, services, tmp_path)


def test_px4_attitude_steps_and_kill_9_fires_px4s_failsafe(
    px4: Gcs, services: Callable[..., Service], tmp_path: Path
) -> None:
    cases.attitude_steps_and_kill_9(px4, services, tmp_path)


def test_px4_identify_then_fly_its_file(px4: Gcs, services: Callable[..., Service], tmp_path: Path) -> None:
    cases.identify_then_fly_its_file(px4, services, tmp_path)


def test_px4_parameters_through_its_forwarding_with_mavproxy(
    services: Callable[..., Service], tmp_path: Path
) -> None:
    cases.parameters_through_routing_with_mavproxy(services, tmp_path, "px4")
