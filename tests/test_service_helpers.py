"""The service test helpers moved to tests/support/service.py; this name is kept for the test
modules of other areas that still import it (no tests here)."""

from support.service import *  # noqa: F403
from support.service import __all__  # noqa: F401
