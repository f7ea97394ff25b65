"""What a scenario asks of its cost map (:class:`CostMapSpec`), and the error a bad map input raises."""

from __future__ import annotations

from dataclasses import dataclass

from planner.maps.gp import Hyperparameters

__all__ = ["CostMapSpec", "MapSourceError"]


class MapSourceError(ValueError):
    """A cost-map data file or parameter is unusable; ``key`` names the scenario key at fault."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key

    def __reduce__(self):  # picklable (a benchmark worker's error reaches its parent process)
        return (type(self), (self.key, str(self)))


@dataclass(frozen=True)
class CostMapSpec:
    """Where a cost map comes from. Paths are absolute (the scenario loader resolves them)."""

    source: str  # "gp-prior" | "measurements" | "raster" | "synthetic-survey"
    resolution: float = 0.1  # m, grid node spacing for interpolation
    normalize: bool = True
    sigma_f2: float | None = None
    length_scale2: float | None = None  # m^2
    noise_var: float | None = None
    seed: int = 0  # prior draw (gp-prior, synthetic-survey) and hyperparameter-fit restarts (others)
    sites: str = "lattice"  # gp-prior: "lattice" or "random"; synthetic-survey: "lawnmower" or "uniform"
    site_spacing: float = 1.0  # m, gp-prior lattice; synthetic-survey: lawnmower flight-line spacing
    n_sites: int = 1500  # gp-prior random sites; synthetic-survey: measurements
    restarts: int = 5
    file: str | None = None
    extent: tuple[float, float, float, float] | None = None  # raster extent; default the workspace
    interpolation: str = "gp"  # raster: "gp" or "bilinear"
    solver: str = "auto"  # measurements: "auto", "exact" or "scalable"
    risk_kappa: float = 0.0  # map = posterior mean + risk_kappa x posterior standard deviation
    fit: bool = True  # synthetic-survey: learn the hyperparameters from the survey, else regress with the true ones

    @property
    def hyperparameters(self) -> Hyperparameters | None:
        """The hyperparameters the scenario gives (a synthetic survey's: the prior it is drawn from), or None."""
        if self.sigma_f2 is None:
            return None
        return Hyperparameters(self.sigma_f2, self.length_scale2, self.noise_var)

    @property
    def regression_hyperparameters(self) -> Hyperparameters | None:
        """The hyperparameters the map's data are regressed with, or None when they are learned from the data
        (a measurements or raster source without them, a synthetic survey with ``fit``)."""
        if self.source == "synthetic-survey" and self.fit:
            return None
        return self.hyperparameters
