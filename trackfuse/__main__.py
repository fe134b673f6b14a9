import sys

from trackfuse.cli import main

sys.exit(main())
