"""``python -m axbycz.cli``: the ``axbycz`` command."""
import sys

from axbycz.cli.main import main

sys.exit(main())
