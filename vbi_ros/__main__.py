"""``python -m vbi_ros ...`` = ``vbi-ros ...``."""
import sys

from vbi_ros.cli import main

sys.exit(main())
