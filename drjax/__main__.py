import sys

from drjax.cli import main

sys.exit(main())
