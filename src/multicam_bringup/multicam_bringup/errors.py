"""The root of multicam_bringup's named errors: every exception class of the package derives from
:class:`MulticamBringupError` (tested), and so from the project's
:class:`~multicam_common.errors.MulticamError` (docs/architecture.md, "Errors")."""

from __future__ import annotations

from multicam_common.errors import MulticamError


class MulticamBringupError(MulticamError):
    """An error of multicam_bringup: the graph, its runs and studies, the multicam command."""
