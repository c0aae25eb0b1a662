"""Alias of :mod:`rabbit_hzd.bezier` (the Bezier math moved below the controller, which uses it).

``import bezier_gaits.bezier`` returns the very module :mod:`rabbit_hzd.bezier`, so
``from bezier_gaits import bezier`` and ``from bezier_gaits.bezier import bezier`` keep
working; new code imports :mod:`rabbit_hzd.bezier`.
"""
import sys

from rabbit_hzd import bezier as _moved

sys.modules[__name__] = _moved
