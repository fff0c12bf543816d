"""``python -m plant.link`` = the emulator."""

import sys

from .emulator import main

sys.exit(main())
