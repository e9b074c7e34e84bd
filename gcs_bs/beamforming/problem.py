"""One slot's beamforming problem as a value, and what an AO run over it returns.

Both the conic AO (``optimiser``) and the paper's Algorithm 2 (``paper``) take a
:class:`SlotProblem` and return an :class:`AoResult`; they import this module and not each
other. Units are noise-normalised (NOTES 5): sigma_k^2 = 1, powers as fractions of Pmax
(``ReducedChannels``), so ``n_p`` and ``pe`` are the processing noise and ``P^e_min`` over
sigma^2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from gcs_bs.beamforming.decision import BeamformingError
from gcs_bs.beamforming.geometry import ReducedChannels
from protocol.link import FBL_FORMULAS, fbl_factor

__all__ = ["AoResult", "FblFormulaError", "SlotProblem", "alpha_max", "fbl_formula_factor"]


class FblFormulaError(BeamformingError):
    """The link names an FBL formula the optimiser does not know."""


def fbl_formula_factor(formula: str) -> float:
    """The factor on the FBL dispersion term of ``formula`` (``protocol.link``'s), or :class:`FblFormulaError`."""
    if formula not in FBL_FORMULAS:
        raise FblFormulaError(f"unknown FBL formula {formula!r} (known: {', '.join(FBL_FORMULAS)})")
    return fbl_factor(formula)


def alpha_max(eta: ArrayLike, p_r: ArrayLike, pe_min: float, eh_active: np.ndarray) -> np.ndarray:
    """Largest PS ratio that still harvests ``pe_min``: ``1 - pe_min / (eta P^r)`` (1 without an EH floor).

    Any consistent units (W, or the normalised ones of :class:`SlotProblem`)."""
    return np.where(eh_active, 1.0 - pe_min / (np.asarray(eta) * np.asarray(p_r)), 1.0)


@dataclass(frozen=True, eq=False)
class SlotProblem:
    """What one slot's optimisation is over, per UAS ``(K,)`` unless said.

    ``h`` are the physical ``(K, Nt)`` channels and ``red`` their reduced normalised form;
    ``g_min`` the SINR thresholds, ``eta`` the EH efficiencies, ``ell`` the MPC costs (the
    fairness weights), ``rate_req`` the required rates (bit/use). ``served`` says who gets a
    data stream and ``eh_active`` whose EH floor holds (both bool; the optimiser drops them
    one by one when the slot is infeasible: :meth:`without_stream`, :meth:`without_eh_floors`).
    """

    h: np.ndarray
    red: ReducedChannels
    g_min: np.ndarray
    eta: np.ndarray
    ell: np.ndarray
    rate_req: np.ndarray
    n_p: float
    pe: float
    pmax_w: float
    noise_w: float
    served: np.ndarray
    eh_active: np.ndarray

    @property
    def n_uas(self) -> int:
        return int(self.h.shape[0])

    def alpha_max(self, p_r: np.ndarray) -> np.ndarray:
        """:func:`alpha_max` for normalised received powers ``p_r`` (noise included)."""
        return alpha_max(self.eta, p_r, self.pe, self.eh_active)

    def without_stream(self, index: int) -> SlotProblem:
        """The same problem with UAS ``index`` unserved."""
        served = self.served.copy()
        served[index] = False
        return replace(self, served=served)

    def without_eh_floors(self) -> SlotProblem:
        """The same problem with every EH floor dropped."""
        return replace(self, eh_active=np.zeros_like(self.eh_active))


@dataclass(frozen=True, eq=False)
class AoResult:
    """Outcome of one AO run: physical blocks ``W_1..W_K, V`` and the split it ended at.

    ``objective`` / ``harvest`` hold the value after every accepted iteration (W; the split
    search's point last, when it gained: then one more than ``iterations``), ``statuses``
    every solve's status. ``probed``: some split probe was tried; ``probe_gained``: one
    improved the objective; ``search_solves``: how many of the solves (the last ones) the
    quasi-Newton split search made (:mod:`~gcs_bs.beamforming.alpha_search`),
    ``search_curvature`` the diagonal of its final inverse Hessian (the next slot's first step).
    """

    ok: bool
    w_blocks: np.ndarray  # (K+1, Nt, Nt) complex, physical watts
    alpha: np.ndarray
    iterations: int
    objective: tuple[float, ...]
    harvest: tuple[float, ...]
    statuses: tuple[str, ...]
    solver_time_s: float
    probed: bool = False
    probe_gained: bool = False
    search_solves: int = 0
    search_curvature: np.ndarray | None = None

    @classmethod
    def failed(cls, alpha0: np.ndarray, statuses: tuple[str, ...], solver_time_s: float) -> AoResult:
        """No feasible iterate: the statuses say why."""
        return cls(False, np.zeros(0), alpha0, 0, (), (), statuses, solver_time_s)
