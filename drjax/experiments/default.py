"""The old name of drjax.experiments.embedded (it clashed with configs/default.py, the default
config): `from drjax.experiments import default` still works and gives that same module."""

import sys

from drjax.experiments import embedded

sys.modules[__name__] = embedded
