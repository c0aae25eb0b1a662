"""Alias of :mod:`rabbit_hzd.gait` (the ``Gait`` type, its file format and the shipped library).

The gait container moved below the controller, which consumes it; ``import
bezier_gaits.gait`` returns the very module :mod:`rabbit_hzd.gait`, so ``from
bezier_gaits.gait import Gait, load_gait`` keeps working.  Gait files on disk are unchanged.
"""
import sys

from rabbit_hzd import gait as _moved

sys.modules[__name__] = _moved
