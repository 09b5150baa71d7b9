"""User-editable parameter files shipped with the package.

``boat.toml`` holds the companion's parameters (every value of the paper, named with its
unit and cited); ``ardupilot/`` holds ``.parm`` files for the flight controller.
"""
from pathlib import Path

PARAMS_DIR = Path(__file__).resolve().parent
DEFAULT_PARAMS_PATH = PARAMS_DIR / "boat.toml"
