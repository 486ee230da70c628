"""The root of multicam_sim's named errors: every exception class of the package derives from
:class:`MulticamSimError` (tested), and so from the project's
:class:`~multicam_common.errors.MulticamError` (docs/architecture.md, "Errors")."""

from __future__ import annotations

from multicam_common.errors import MulticamError


class MulticamSimError(MulticamError):
    """An error of multicam_sim: the simulated scene, the magnet driver and its backends."""
