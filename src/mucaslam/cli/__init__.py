"""The ``mucaslam`` command line: argparse built from the stage configs, one module per verb.

Verb modules only parse options and call their stage; :data:`mucaslam.cli.main.COMMANDS` maps each verb to its
module, imported only when that verb runs.
"""

from mucaslam.cli.main import main

__all__ = ["main"]
