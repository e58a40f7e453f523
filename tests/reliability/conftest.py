"""The daemon's fixtures (tests/offboard/conftest.py) for the reliability suite."""

from tests.offboard.conftest import emulator  # noqa: F401  (a fixture)
