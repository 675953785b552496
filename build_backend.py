"""setuptools' build backend, unchanged but for one setting.

With PYTHONDONTWRITEBYTECODE set, setuptools' build_py and install_lib print "byte-compiling is
disabled, skipping" on every build, although a wheel ships no bytecode either way (the project
does not ask for compiled files). The build itself never writes bytecode, so the flag is cleared
for the build process only.
"""

import sys

sys.dont_write_bytecode = False

from setuptools.build_meta import *  # noqa: E402, F403
