"""``givnav.eval``: the evaluation API under the name the CLI uses (see givnav.evaluation)."""
from givnav.evaluation import *  # noqa: F401,F403
from givnav.evaluation import __all__  # noqa: F401
