import sys

from pctp_sumo.cli import main

sys.exit(main())
