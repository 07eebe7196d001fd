"""Plume models behind one interface (`base.Plume`): the paper's Gaussian model, a filament
(puff) model and frames loaded from a file. `make_plume(cfg)` picks one from a PlumeConfig."""

from __future__ import annotations

from sim.plumes.base import Plume


def make_plume(cfg, bounds: tuple[float, float, float, float] = (0.0, 30.0, 0.0, 40.0)) -> Plume:
    """Build the plume named by cfg.model from a sim.config.PlumeConfig.

    bounds (xmin, xmax, ymin, ymax) is the arena: filament puffs leaving it are dropped."""
    if cfg.model == "gaussian":
        from sim.plumes.gaussian import GaussianPlume

        return GaussianPlume.from_config(cfg)
    if cfg.model == "filament":
        from sim.plumes.filament import FilamentPlume

        return FilamentPlume.from_config(cfg, bounds)
    from sim.plumes.frames import FramesPlume

    return FramesPlume.from_config(cfg)


__all__ = ["Plume", "make_plume"]
