"""One frozen configuration object selects the model variant and its hyperparameters.

Defaults follow the paper's Table A1 (f_A 1-16-1, f_B 1-3-1, f_E 6-16-1, lr 0.01, up to 200
epochs, encoder 96, decoder 96, early-stopping patience 10). The variant flags are derived:

| variant    | structure | physics loss | hard constraint |
| ---------- | --------- | ------------ | --------------- |
| `pimodnn`  | yes       | yes          | yes             |
| `modnn_c`  | yes       | yes          | no              |
| `modnn_l`  | yes       | no           | yes             |
| `modnn_lc` | yes       | no           | no              |
| `lstm`     | no        | no           | no              |
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, get_args

from pipeline.constants import STEPS_PER_DAY

# The variants in the order the priors are added (the study's order); the one definition of
# which variant carries which prior (paper §2.2.4). Everything else derives from these.
Variant = Literal["lstm", "modnn_lc", "modnn_l", "modnn_c", "pimodnn"]
VARIANTS: tuple[str, ...] = get_args(Variant)
STRUCTURE, LOSS, CONSTRAINT = "structure", "loss", "constraint"
PRIORS = (STRUCTURE, LOSS, CONSTRAINT)
VARIANT_PRIORS: dict[str, frozenset[str]] = {
    "lstm": frozenset(),
    "modnn_lc": frozenset({STRUCTURE}),
    "modnn_l": frozenset({STRUCTURE, CONSTRAINT}),  # no physics loss
    "modnn_c": frozenset({STRUCTURE, LOSS}),  # no constraint
    "pimodnn": frozenset({STRUCTURE, LOSS, CONSTRAINT}),
}
CONSTRAINED_VARIANTS: tuple[str, ...] = tuple(
    v for v in VARIANTS if CONSTRAINT in VARIANT_PRIORS[v]
)


# The stated range of every numeric setting: a site file's [model.fit] or a flag outside it
# is one line, not a traceback or a fit that learns nothing at exit 0.
BOUNDS: dict[str, tuple[float, float]] = {
    "fa_hidden": (0, 4096),  # 0: a linear module (a non-negative gain)
    "fb_hidden": (0, 4096),
    "fe_hidden": (0, 4096),
    "lstm_hidden": (1, 4096),
    "fb_slope_max": (0.5, 1000.0),
    "encoder_len": (1, 96 * 60),
    "decoder_len": (1, 96 * 60),
    "alpha": (0.0, 1e6),
    "encoder_teacher_ratio": (0.0, 1.0),
    "hvac_off_weight": (0.0, 1e6),
    "hvac_off_w": (0.0, 1e9),
    "lr": (0.0, 10.0),
    "epochs": (1, 100_000),
    "patience": (1, 100_000),
    "batch_size": (1, 1 << 20),
    "weight_decay": (0.0, 10.0),
    "grad_clip": (0.0, 1e6),
    "seed": (0, 2**32 - 1),
    "threads": (1, 1024),
    "max_train_seconds": (0.0, 1e9),
    "max_train_windows": (0, 1 << 40),  # 0 is refused by the fit itself (FitFailed)
}
OPTIONAL = {"max_train_seconds", "max_train_windows"}


@dataclass(frozen=True)
class ModelConfig:
    variant: Variant = "pimodnn"
    # Table A1 module sizes (input, hidden, output): f_A 1-16-1, f_B 1-3-1, f_E 6-16-1. In the
    # constrained variants the GRU gets the 5 disturbances only (x acts through a bounded
    # conductance instead); Table A1's look-back "window length 8" is for a feed-forward f_E.
    fa_hidden: int = 16
    fb_hidden: int = 3
    # Initial input slopes of f_B's units: 0.5..fb_slope_max in model units of load (geometric
    # when above 1.5). A large value starts some units as soft on/off steps of the load, which
    # the optimiser otherwise reaches only slowly. 1.5: the paper's evenly spread units.
    fb_slope_max: float = 1.5
    fe_hidden: int = 16
    lstm_hidden: int = 24  # the plain LSTM baseline
    encoder_len: int = STEPS_PER_DAY
    decoder_len: int = STEPS_PER_DAY
    # A second, slow state (thermal mass) coupled to the zone air; keeps the sign guarantee.
    thermal_mass: bool = True
    # Whether the GRU also sees outdoor temperature (it always acts through the conductance).
    gru_outdoor: bool = True
    # Physics-informed loss: MSE(T) + alpha * mean|dT_meas - dT_pred| (paper Eq 2-4).
    alpha: float = 3.0  # on model-scaled temperatures; weights the rare HVAC-off transients
    # Share of encoder steps that see the measured (not the predicted) temperature in training.
    encoder_teacher_ratio: float = 0.5
    # Windows whose horizon has the HVAC off (|load| < hvac_off_w) weigh 1 + hvac_off_weight x
    # (their share of such steps) in the training loss: free-floating periods are rare in summer
    # data, and the forecast has to extrapolate to them. 0: every window alike (the paper).
    hvac_off_weight: float = 0.0
    hvac_off_w: float = 50.0
    lr: float = 0.01
    epochs: int = 200
    patience: int = 10
    batch_size: int = 256
    weight_decay: float = 1e-3
    # Apply weight decay to the physical gains too (pulls them to arbitrary values), or only to
    # the black-box parts (GRU, its head, the LSTM).
    decay_physics: bool = False
    grad_clip: float = 1.0
    seed: int = 0
    threads: int = 1  # one thread beats two for a model this small
    max_train_seconds: float | None = None  # optional wall-clock cap on training
    # Long histories (months): a fresh random subset of this many training windows per epoch.
    # Neighbouring windows overlap in 191 of 192 steps, so a subset loses little per epoch.
    max_train_windows: int | None = None

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(
                f"unknown variant {self.variant!r} (expected one of {', '.join(VARIANTS)})"
            )
        for name, (lo, hi) in BOUNDS.items():
            v = getattr(self, name)
            if v is None and name in OPTIONAL:
                continue
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v}")
            if not lo <= v <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
        if self.lr <= 0:
            raise ValueError(f"lr must be > 0, got {self.lr:g}")

    @property
    def structure(self) -> bool:
        """Modular physics structure (f_A, f_B, f_E time stepper) instead of a black box."""
        return STRUCTURE in VARIANT_PRIORS[self.variant]

    @property
    def physics_loss(self) -> bool:
        return LOSS in VARIANT_PRIORS[self.variant]

    @property
    def constrained(self) -> bool:
        """Hard monotonicity constraint dT/du >= 0, by construction."""
        return CONSTRAINT in VARIANT_PRIORS[self.variant]

    @property
    def window_len(self) -> int:
        return self.encoder_len + self.decoder_len

    def replace(self, **changes: Any) -> ModelConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass(frozen=True)
class SearchParam:
    """One ModelConfig field the tuner may set (`pipeline/study/tuning.py`), with its range.

    `prior`: the variant must carry it for the field to matter ("structure": f_A/f_B/f_E and
    the thermal mass; "loss": the physics loss's alpha; "black_box": the plain LSTM only;
    None: every variant)."""

    name: str
    kind: Literal["float", "int", "bool"]
    low: float = 0.0
    high: float = 1.0
    log: bool = False
    prior: str | None = None

    def applies(self, cfg: ModelConfig) -> bool:
        if self.prior == "black_box":
            return not cfg.structure
        return self.prior is None or self.prior in VARIANT_PRIORS[cfg.variant]


# What `thermopilot tune` searches, declared once. Every field keeps the constrained variants'
# sign guarantee structural: the proof in model.py holds for any weights, any module sizes, with
# or without the thermal mass, so TRV 0 and no wrong sign hold in every trial (a test shows it).
# Not searched: the window lengths (they change what a window and the test metric are), the
# epochs/patience budget, the seed, and f_A at 0 hidden units (the slower PyTorch step loop).
SEARCH_SPACE: tuple[SearchParam, ...] = (
    SearchParam("fa_hidden", "int", 4, 32, log=True, prior=STRUCTURE),
    SearchParam("fb_hidden", "int", 1, 8, prior=STRUCTURE),
    SearchParam("fb_slope_max", "float", 1.0, 30.0, log=True, prior=STRUCTURE),
    SearchParam("fe_hidden", "int", 4, 32, log=True, prior=STRUCTURE),
    SearchParam("thermal_mass", "bool", prior=STRUCTURE),
    SearchParam("gru_outdoor", "bool", prior=STRUCTURE),
    SearchParam("alpha", "float", 0.1, 10.0, log=True, prior=LOSS),
    SearchParam("lstm_hidden", "int", 8, 64, log=True, prior="black_box"),
    SearchParam("encoder_teacher_ratio", "float", 0.0, 1.0),
    SearchParam("hvac_off_weight", "float", 0.0, 4.0),
    SearchParam("lr", "float", 2e-3, 3e-2, log=True),
    SearchParam("weight_decay", "float", 1e-5, 1e-2, log=True),
)


# ModelConfig fields a run sets from its own flags or config, so a site file's [model.fit] may not.
RUN_FIELDS = ("variant", "seed", "threads")


def site_fit_changes(table: dict[str, Any]) -> dict[str, Any]:
    """A site file's `[model.fit]` table as ModelConfig changes, names and types checked (one
    definition for `thermopilot fit` and the `pimodnn_model` asset). ValueError names the key."""
    defaults = ModelConfig()
    names = {f.name for f in dataclasses.fields(ModelConfig)} - set(RUN_FIELDS)
    changes: dict[str, Any] = {}
    for key, value in table.items():
        where = f"model.fit.{key}"
        if key not in names:
            raise ValueError(
                f"{where}: not a model setting (expected one of {', '.join(sorted(names))})"
            )
        default = getattr(defaults, key)
        if isinstance(default, bool) or isinstance(value, bool):
            ok = isinstance(default, bool) and isinstance(value, bool)
        elif isinstance(default, float):
            ok = isinstance(value, int | float)
            value = float(value)
        else:  # int, or None for an optional number
            ok = isinstance(value, int) or (default is None and isinstance(value, float))
        if not ok:
            raise ValueError(f"{where}: expected {type(default).__name__}, got {value!r}")
        changes[key] = value
    try:
        ModelConfig(**changes)
    except ValueError as e:
        raise ValueError(f"model.fit: {e}") from e
    return changes
