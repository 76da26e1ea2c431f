"""``python -m shrinkfold``."""

import sys

from shrinkfold.cli import main

sys.exit(main())
