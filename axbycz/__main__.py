"""``python -m axbycz``: the axbycz command."""
import sys

from axbycz.cli import main

sys.exit(main())
