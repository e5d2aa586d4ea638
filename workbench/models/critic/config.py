"""Configuration of the critic Q(s, a) and of its training by in-sample planning.

One dataclass holds both, because the checkpoint must say how its return targets were made
(aggregation, gamma, candidates, MC-dropout passes) as well as how to rebuild the network.
``context``, ``horizon``, ``depth_keys`` and ``depth_shape`` are copied from the policy whose
candidates the critic scores: the critic must see the same context and chunk shapes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal

from workbench.data.episodes import DEPTH_KEYS, STATE_KEYS
from workbench.presets import NUM_CANDIDATES
from workbench.vocabulary import AGGREGATIONS

Aggregation = Literal["uncertainty", "softmax", "none"]


@dataclass
class CriticConfig:
    # --- shapes shared with the policy -------------------------------------------------
    context: int = 2
    """C: observations in a context (the policy's)."""
    horizon: int = 8
    """H: actions in a chunk (the policy's)."""
    depth_keys: tuple[str, ...] = DEPTH_KEYS
    """Depth cameras the critic looks at; empty for a state-only critic."""
    depth_shape: tuple[int, int] = (64, 64)
    """(H, W) of every depth image."""
    state_keys: tuple[str, ...] = STATE_KEYS
    """Low-dim observation keys (the policy's; see workbench.obs_spec)."""
    depth_max_m: float = 10.0
    """Depth beyond this is clipped before normalisation (same meaning as the policy's)."""
    position_log_m: float = 0.1
    """Metres: the state's position dimensions are log-scaled beyond this before the
    standardisation (the policy's, copied from it). Without it the critic saw one standardisation
    over six modes, where 8 cm and 1 cm from the drawer handle differ by 3 % of a std
    (``handle_rel_tcp`` x: std 2.38 m over all modes), so a chunk closing the gripper short of the
    handle scored like one closing at it."""
    log_angles: bool = True
    """The goals' yaw sines log-mapped too (the policy's, copied from it)."""
    base_action_log: float = 0.0
    """Action units: the candidates' v and omega log-scaled beyond this (the policy's, copied from it)."""

    # --- network -----------------------------------------------------------------------
    d_model: int = 64
    """Width of the observation tokens from the shared ObservationEncoder."""
    hidden_dim: int = 256
    """Width of the Q head."""
    head_layers: int = 2
    """Hidden layers of the Q head after the first (each preceded by dropout)."""
    cnn_channels: tuple[int, ...] = (8, 16, 32, 32)
    """Channels of the depth CNN's stride-2 convolutions (narrower than the policy's: the critic
    encodes every next context of the dataset once per planning iteration)."""
    dropout: float = 0.1
    """Dropout probability inside the Q head: on while training, and for the MC-dropout passes."""

    # --- in-sample planning ------------------------------------------------------------
    aggregation: Aggregation = "uncertainty"
    """V_{n+} from the K candidates: ``uncertainty`` (weights 1/variance over MC dropout, the
    paper), ``softmax`` (SfBC), ``none`` (plain discounted returns, no planning)."""
    gamma: float = 0.99
    """The discount, per chunk decision or per control step (``discount``)."""
    discount: Literal["per_chunk", "per_step"] = "per_chunk"
    """``per_chunk``: ``gamma`` once per context-chunk sample, as the paper's recursion
    ``R_n = r_n + gamma max(R_{n+}, V_{n+})`` discounts (a per-step ``gamma ** (1 / H)``, horizon
    1 / (1 - gamma) = 100 chunks = 800 steps at H = 8); ``per_step``: ``gamma`` every control step,
    ``gamma ** H`` a chunk (the earlier setting: 0.99 ** 1,000 = 4e-5 a thousand steps before the
    reward, below the critic's MC-dropout noise; docs/findings.md, "Critic discount")."""
    num_candidates: int = NUM_CANDIDATES
    """K: policy samples at every next context."""
    mc_passes: int = 8
    """M: Monte-Carlo dropout passes per candidate for its variance."""
    softmax_temperature: float = 1.0
    """Temperature of the softmax aggregation, in units of the std of the current return
    targets (SfBC applies its softmax to normalised values)."""
    variance_eps: float = 1e-8
    """Added to each MC-dropout variance before inverting it (return units squared)."""
    resample_candidates: bool = False
    """True: fresh policy candidates at the start of every planning iteration (cached for that
    iteration). False: the candidates of iteration 1 are reused for all iterations (SfBC)."""
    flow_steps: int | None = None
    """ODE steps for the policy's candidates; None: the policy's own default."""

    # --- contrast ------------------------------------------------------------------------
    negatives: tuple[str, ...] = ()
    """Graded negatives trained beside every demo chunk (workbench/models/critic/negatives.py):
    some of ``noise``, ``gripper``, ``truncate``; empty: the paper's critic, demos only."""
    negative_beta: float = 3.0
    """A negative's target is the demo's ``R * max(0, 1 - beta * d)``, d its distance to the demo chunk."""
    ranking_weight: float = 1.0
    """Weight of the pairwise hinge that keeps Q(demo) - Q(negative) at least their targets' gap."""

    # --- training ------------------------------------------------------------------------
    iterations: int = 3
    """Planning iterations after iteration 0 (iteration 0 trains on plain returns)."""
    epochs_per_iteration: int = 10
    """Passes over all samples of critic MSE training per iteration."""
    batch_size: int = 256
    """Samples per critic training step."""
    value_batch_size: int = 256
    """Next contexts per batch when sampling candidates and computing V_{n+}."""
    lr: float = 3e-4
    """AdamW learning rate (a fresh optimiser each iteration: the targets change)."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    stride: int = 1
    """Decision times every ``stride`` steps; must divide ``horizon`` so that n+ is a sample."""
    return_std_floor: float = 0.1
    """Lower bound of the return std used to normalise targets (mostly-zero returns)."""
    seed: int = 0
    """Seeds candidate sampling, dropout, shuffling and initialisation."""

    extra: dict = field(default_factory=dict)
    """Free-form provenance (policy path, scale preset...), saved with the checkpoint."""

    def __post_init__(self) -> None:
        self.depth_keys = tuple(self.depth_keys)
        self.depth_shape = tuple(self.depth_shape)
        self.cnn_channels = tuple(self.cnn_channels)
        self.state_keys = tuple(self.state_keys)
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {self.aggregation!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.aggregation == "uncertainty" and (self.dropout <= 0.0 or self.mc_passes < 2):
            raise ValueError(
                "aggregation 'uncertainty' needs dropout > 0 and mc_passes >= 2 "
                f"(got dropout={self.dropout}, mc_passes={self.mc_passes})"
            )
        if self.discount not in ("per_chunk", "per_step"):
            raise ValueError(f"discount must be 'per_chunk' or 'per_step', got {self.discount!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.num_candidates < 1:
            raise ValueError(f"num_candidates must be >= 1, got {self.num_candidates}")
        if self.softmax_temperature <= 0:
            raise ValueError(f"softmax_temperature must be > 0, got {self.softmax_temperature}")
        if self.stride < 1 or self.horizon % self.stride:
            raise ValueError(
                f"stride ({self.stride}) must divide horizon ({self.horizon}) so that the "
                "next chunk n+ starts on a sample"
            )
        self.negatives = tuple(self.negatives)
        from workbench.models.critic.negatives import NEGATIVE_KINDS

        if set(self.negatives) - set(NEGATIVE_KINDS):
            raise ValueError(f"negatives must be some of {NEGATIVE_KINDS}, got {self.negatives!r}")
        if self.negative_beta < 0 or self.ranking_weight < 0:
            raise ValueError(
                f"negative_beta and ranking_weight must be >= 0, got {self.negative_beta}, {self.ranking_weight}"
            )
        if self.iterations < 0 or self.epochs_per_iteration < 0:
            raise ValueError(
                f"iterations and epochs_per_iteration must be >= 0, got {self.iterations}, {self.epochs_per_iteration}"
            )

    @property
    def step_gamma(self) -> float:
        """The discount of one control step (what the sample index and the recursion apply)."""
        return self.gamma if self.discount == "per_step" else self.gamma ** (1.0 / self.horizon)

    def to_json(self) -> dict:
        d = asdict(self)
        for k in ("depth_keys", "depth_shape", "cnn_channels", "state_keys", "negatives"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_json(cls, d: dict) -> "CriticConfig":
        from workbench.obs_spec import saved_config

        # a critic saved before the discount was selectable discounted every control step
        return saved_config(cls, {"discount": "per_step", **d}, "critic", "train it again")

    #: Fields that change what the return targets mean; a resumed run must keep them.
    TARGET_FIELDS = (
        "context",
        "horizon",
        "depth_keys",
        "depth_shape",
        "state_keys",
        "position_log_m",
        "log_angles",
        "base_action_log",
        "aggregation",
        "gamma",
        "discount",
        "num_candidates",
        "mc_passes",
        "softmax_temperature",
        "variance_eps",
        "resample_candidates",
        "flow_steps",
        "stride",
        "dropout",
        "d_model",
        "hidden_dim",
        "head_layers",
        "cnn_channels",
        "seed",
        "epochs_per_iteration",
        "batch_size",
        "lr",
        "weight_decay",
        "return_std_floor",
        "value_batch_size",
        "negatives",
        "negative_beta",
        "ranking_weight",
    )
