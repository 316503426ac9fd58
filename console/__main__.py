"""``python -m console``: the operator console (see :mod:`console.app`)."""

import sys

from console.app import main

sys.exit(main())
