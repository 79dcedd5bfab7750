"""A test plugin module that calls sys.exit while it is imported (as a script turned into
a module by mistake does); discovery must list it as broken and go on."""

import sys

sys.exit(3)
