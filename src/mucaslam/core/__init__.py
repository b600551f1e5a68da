"""The floor every stage stands on: records, rigs, poses, sequences and their sync, configs, errors, atomic files.

Imports nothing else of mucaslam.

Import from the modules themselves (``mucaslam.core.types``, ``.rig``, ``.sequence``, ``.errors``, ...): this
package re-exports nothing, so importing one module never loads the others.
"""

from __future__ import annotations

__all__: list[str] = []
