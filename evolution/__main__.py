"""`python -m evolution` is `python -m evolution.run`."""
import sys

from .run import main

sys.exit(main())
