"""``python -m twoview_servo_ros.cli``: the same as ``twoview-servo``."""
import sys

from . import main

sys.exit(main())
