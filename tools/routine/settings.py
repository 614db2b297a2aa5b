"""The routine's settings, as the cell's ``routine`` section parsed them.

:class:`RoutineSettings` is part of the one cell object and lives with it in
``armcal.cell_config.routine`` (every layer may import it there: the simulated world reads
the sphere's distance from it); the routine's modules take it from here.
"""

from __future__ import annotations

from armcal.cell_config.routine import MAX_POSES, ROUTINE_KEYS, RoutineSettings

__all__ = ["MAX_POSES", "ROUTINE_KEYS", "RoutineSettings"]
