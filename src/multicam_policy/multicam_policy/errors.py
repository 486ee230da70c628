"""The root of multicam_policy's named errors: every exception class of the package derives from
:class:`MulticamPolicyError` (tested), and so from the project's
:class:`~multicam_common.errors.MulticamError` (docs/architecture.md, "Errors")."""

from __future__ import annotations

from multicam_common.errors import MulticamError


class MulticamPolicyError(MulticamError):
    """An error of multicam_policy: the algorithms, their training and checkpoints."""
