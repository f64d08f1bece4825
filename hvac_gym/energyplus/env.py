"""``HVACSupermarketEplus-v0``: HVACSupermarket-v0 with EnergyPlus as the building engine.

Same observation (:data:`hvac_gym.env.OBSERVATION_NAMES`), actions and masks (:func:`hvac_gym.action_mask`),
reward, calendar, prices and ``info`` keys as the RC backend: the env is :class:`hvac_gym.env.HVACSupermarketEnv`
with :class:`hvac_gym.energyplus.engine.EnergyPlusEngine` as its engine; the building is the DOE reference
supermarket simulated by EnergyPlus (:mod:`hvac_gym.energyplus.idf`, :mod:`hvac_gym.energyplus.runner`). See
``docs/energyplus.md``.
"""

from __future__ import annotations

from ..engine import EngineSetup
from ..env import HVACSupermarketEnv
from .engine import WARMUP_DAYS, EnergyPlusEngine


class HVACSupermarketEplusEnv(HVACSupermarketEnv):
    """HVACSupermarket-v0 on EnergyPlus (arguments as :class:`hvac_gym.env.HVACSupermarketEnv`, plus ``tmp_dir``).

    One EnergyPlus run covers the period from the first episode day (after a ``WARMUP_DAYS`` PI-CONST warm-up) to
    ``end_date``; ``reset()`` continues it to the next opening day (the night is simulated by EnergyPlus on
    the building's own schedules and its energy is in the reset ``info``), a jump or a ``seed`` starts a new
    run. ``close()`` (or garbage collection) stops the run and removes its temporary folder.

    :param tmp_dir: parent of the temporary folder (default: the system temp dir).
    :param extra_variables: EnergyPlus output variables ``((name, key), ...)`` recorded at every zone time step
        (nights included) into :attr:`extra_trace` (a list of ``(slot, values)`` over all runs): diagnostics only.
    """

    def __init__(self, *args, tmp_dir: str | None = None, extra_variables: tuple = (), **kwargs):
        self.tmp_dir = tmp_dir
        self.extra_variables = tuple(extra_variables)
        super().__init__(*args, **kwargs)

    def make_engine(self, setup: EngineSetup) -> EnergyPlusEngine:
        """The EnergyPlus engine (``tmp_dir``, ``extra_variables``)."""
        return EnergyPlusEngine(setup, self.tmp_dir, self.extra_variables)

    @property
    def extra_trace(self) -> list:
        """The ``extra_variables`` records ``(slot, values)`` of all runs so far."""
        return self.engine.extra_trace


__all__ = ["WARMUP_DAYS", "HVACSupermarketEplusEnv"]
