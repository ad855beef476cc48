"""Incremental learning of a GP forward model: the thesis's add / replace / adapt / forget rules.

Each new training pair (x, y) is first predicted by the current model, and the outcome
decides what happens to it (thesis section 3.2, "Incremental learning"):

1. add: the model lacks data here (the predictive variance is a large fraction of the
   prior variance), so the point is appended;
2. replace: the model knows this region and the error is at noise level: the point
   would only add complexity, so it replaces its closest (or oldest) neighbour (an error
   above noise level but short of rule 3 adds the point: the model is not yet accurate);
3. adapt: the model is confident here but wrong (the error is many predictive standard
   deviations): the system has changed, so the neighbours that interfere with the new
   point are removed and the point is inserted. One surprise removes at most
   `adapt_max_remove` neighbours, the most correlated first: the thesis removes "the
   training data interfering with the recent observations", and a real change keeps
   surprising the model (each surprise removes more), while a single outlier (a contact,
   a bounce) must not wipe a whole well-learnt region;
4. forget: beyond `max_points`, the oldest points are dropped.

Neighbours are measured with the GP's own covariance: x_i is a neighbour of x when
k(x, x_i) / sf^2 exceeds `neighbour_correlation`. Rule 2 uses the output whose
lengthscales are shortest on average (the most local); rule 3 uses the output whose
prediction was the most wrong, because its points are the ones that interfere.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from smc_agents.gp.exact import ExactGP
from smc_agents.gp.kernel import se_kernel

logger = logging.getLogger(__name__)

RULES = ("add", "replace", "adapt", "forget")


def check_settings(max_points: int, replace: str, adapt_max_remove: int | None) -> None:
    """Raise a ValueError naming the setting if one of the data manager's settings is out of range."""
    if replace not in ("closest", "oldest"):
        raise ValueError(f"replace={replace!r} is not accepted; accepted values: ('closest', 'oldest')")
    if max_points < 1:
        raise ValueError(f"max_points must be >= 1, got {max_points}")
    if adapt_max_remove is not None and adapt_max_remove < 1:
        raise ValueError(f"adapt_max_remove must be >= 1 or None, got {adapt_max_remove}")


@dataclass
class Decision:
    """What the data manager did with one point, and why."""

    rule: str
    variance_ratio: float  # predictive variance / prior variance (max over outputs)
    error_score: float  # max over outputs of |y - mean| / predictive std (noise included)
    removed: list[int] = field(default_factory=list)  # ids of the points removed (by the rule, then by forgetting)
    forgotten: int = 0  # how many of them the size cap forgot (rule 4)


class IncrementalGPDataset:
    """Keeps an ExactGP's training set small and current with the four rules.

    Args:
        gp: the model it manages (its hyperparameters are used for every decision).
        max_points: dataset cap; the oldest points beyond it are forgotten.
        variance_threshold: a variance ratio above this means "lacks data" (rule 1).
        adapt_threshold: an error above this many predictive standard deviations, where
            the model is confident, means "the system changed" (rule 3); below it the
            error counts as noise (rule 2).
        neighbour_correlation: kernel correlation above which a point is a neighbour.
        noise_threshold: an error up to this many predictive standard deviations is noise level.
        replace: which neighbour a noise-level point replaces, "closest" or "oldest".
        adapt_max_remove: most neighbours one adapt decision removes (the most correlated);
            None removes every neighbour.
    """

    def __init__(
        self,
        gp: ExactGP,
        max_points: int = 500,
        variance_threshold: float = 0.05,
        adapt_threshold: float = 5.0,
        neighbour_correlation: float = 0.6,
        replace: str = "closest",
        noise_threshold: float = 2.0,
        adapt_max_remove: int | None = 10,
    ) -> None:
        self.gp = gp
        self.configure(max_points=max_points, variance_threshold=variance_threshold, adapt_threshold=adapt_threshold,
                       neighbour_correlation=neighbour_correlation, replace=replace, noise_threshold=noise_threshold,
                       adapt_max_remove=adapt_max_remove)
        self.ids = np.empty(0, dtype=np.int64)  # insertion order of every stored point
        self._next_id = 0
        self.counts = {rule: 0 for rule in RULES}

    def configure(
        self,
        max_points: int,
        variance_threshold: float,
        adapt_threshold: float,
        neighbour_correlation: float,
        replace: str,
        noise_threshold: float,
        adapt_max_remove: int | None,
    ) -> None:
        """Set the rules' settings (validated); they take effect at the next decision."""
        check_settings(max_points=max_points, replace=replace, adapt_max_remove=adapt_max_remove)
        self.max_points = int(max_points)
        self.variance_threshold = float(variance_threshold)
        self.adapt_threshold = float(adapt_threshold)
        self.noise_threshold = float(noise_threshold)
        self.neighbour_correlation = float(neighbour_correlation)
        self.replace = replace
        self.adapt_max_remove = None if adapt_max_remove is None else int(adapt_max_remove)

    def __len__(self) -> int:
        return self.gp.n_points

    # ---- the decision ------------------------------------------------------------------
    def assess(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predictive mean, variance (noise-free) and noise variance at x (one point)."""
        mean, var = self.gp.predict(x[None, :])
        return mean[0], var[0], self.gp.noise_var

    def decide(self, x: np.ndarray, y: np.ndarray) -> Decision:
        """Which rule applies to (x, y), without changing anything."""
        if self.gp.n_points == 0:
            return Decision("add", 1.0, np.inf)
        mean, var, noise = self.assess(x)
        variance_ratio = float(np.max(var / self.gp.signal_var))
        scores = np.abs(y - mean) / np.sqrt(var + noise)  # per output
        error_score = float(np.max(scores))
        if variance_ratio > self.variance_threshold:
            return Decision("add", variance_ratio, error_score)
        if error_score > self.adapt_threshold:
            # The interfering points are the neighbours under the kernel of the output that was
            # wrong: an output with long lengthscales is predicted from far-away points, which a
            # neighbourhood measured with another output's short lengthscales would leave in place.
            correlations = self.correlations(x, output=int(np.argmax(scores)))
            neighbours = np.flatnonzero(correlations > self.neighbour_correlation)
            closest_first = neighbours[np.argsort(-correlations[neighbours], kind="stable")]
            interfering = closest_first[: self.adapt_max_remove]
            return Decision("adapt", variance_ratio, error_score, removed=[int(self.ids[i]) for i in interfering])
        correlations = self.correlations(x)
        neighbours = np.flatnonzero(correlations > self.neighbour_correlation)
        if len(neighbours) == 0 or error_score > self.noise_threshold:
            return Decision("add", variance_ratio, error_score)
        if self.replace == "closest":
            victim = neighbours[np.argmax(correlations[neighbours])]
        else:
            victim = neighbours[np.argmin(self.ids[neighbours])]
        return Decision("replace", variance_ratio, error_score, removed=[int(self.ids[victim])])

    def correlations(self, x: np.ndarray, output: int | None = None) -> np.ndarray:
        """k(x, x_i) / sf^2 for every stored point, with `output`'s lengthscales (default: the most local output's)."""
        if output is None:
            output = int(np.argmin(self.gp.log_lengthscales.mean(axis=1)))
        k = se_kernel(self.gp.X, x[None, :], self.gp.log_lengthscales[output : output + 1], np.zeros(1))
        return k[0, :, 0]

    def neighbours(self, x: np.ndarray) -> np.ndarray:
        """Indices (positions) of the stored points that are neighbours of x."""
        return np.flatnonzero(self.correlations(x) > self.neighbour_correlation)

    # ---- applying it ---------------------------------------------------------------------
    def update(self, x: np.ndarray, y: np.ndarray) -> Decision:
        """Decide for (x, y), apply the rule, then forget beyond the cap."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        decision = self.decide(x, y)
        if decision.removed:
            self._remove_ids(decision.removed)
        self._append(x, y)
        self.counts[decision.rule] += 1
        forgotten = self.forget()
        if forgotten:
            decision.removed += forgotten
            decision.forgotten = len(forgotten)
        logger.debug("data manager: %s (variance ratio %.3g, error %.3g sd, removed %s)",
                     decision.rule, decision.variance_ratio, decision.error_score, decision.removed)
        return decision

    def forget(self) -> list[int]:
        """Drop the oldest points beyond max_points; returns their ids."""
        excess = self.gp.n_points - self.max_points
        if excess <= 0:
            return []
        oldest = np.argsort(self.ids)[:excess]
        removed = [int(i) for i in self.ids[oldest]]
        self._remove_positions(oldest)
        self.counts["forget"] += excess
        return removed

    def extend(self, X: np.ndarray, Y: np.ndarray) -> None:
        """Append points without decisions (initial data, or a refit's data set)."""
        for x, y in zip(X, Y):
            self._append(x, y)
        self.forget()

    def _append(self, x: np.ndarray, y: np.ndarray) -> None:
        self.gp.append(x, y)
        self.ids = np.append(self.ids, self._next_id)
        self._next_id += 1

    def _remove_ids(self, ids: list[int]) -> None:
        self._remove_positions(np.flatnonzero(np.isin(self.ids, ids)))

    def _remove_positions(self, positions: np.ndarray) -> None:
        positions = np.sort(np.asarray(positions, dtype=np.int64))
        if positions.size == 0:
            return
        if positions.size >= self.gp.n_points:
            self.gp.set_data(self.gp.X[:0], self.gp.Y[:0])
        else:
            self.gp.remove([int(p) for p in positions])
        self.ids = np.delete(self.ids, positions)

    # ---- persistence ---------------------------------------------------------------------
    def state_dict(self, include_factors: bool = False) -> dict[str, np.ndarray | int | float]:
        """Arrays and numbers that load_state_dict restores; `include_factors` as in ExactGP.state_dict."""
        state = {f"gp_{key}": value for key, value in self.gp.state_dict(include_factors).items()}
        state.update(ids=self.ids, next_id=self._next_id, counts=np.array([self.counts[r] for r in RULES]))
        return state

    def load_state_dict(self, state: dict) -> None:
        self.gp = ExactGP.from_state_dict({key[3:]: value for key, value in state.items() if key.startswith("gp_")})
        self.ids = np.asarray(state["ids"], dtype=np.int64)
        self._next_id = int(state["next_id"])
        self.counts = dict(zip(RULES, (int(c) for c in state["counts"])))
