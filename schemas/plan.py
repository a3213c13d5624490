"""Request models of POST /plan (the HTTP contract, shared/design/API.md; the response's are
in :mod:`schemas.response`).

Every model forbids unknown fields and non-finite numbers, so a typo or a NaN/Infinity token is
a 422 that names the field. Motion laws are compiled here (the allow-list parser of
:mod:`solvers.motion`) so a malformed expression is reported at its field with its column.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Protocol

from pydantic import (
    Discriminator,
    Field,
    StrictBool,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from schemas.base import StrictModel
from schemas.chart import (
    MAX_ZONES,
    FrameIn,
    LatLon,
    RegionIn,
    ZoneIn,
    check_radius,
    localise,
)
from schemas.colregs import ColregsIn
from schemas.contacts import ContactIn
from schemas.forecast import AnyCurrent, Current
from solvers.budget import MAX_SECONDS
from solvers.motion import CONSTANT_VELOCITY, compile_law

# strict: a JSON true or "2" is not a number here
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
#: The first character of a discriminated union's tags (not a field name): an error's
#: location leaves them out (service.inputs.validation), so a client reads ``horizon.min``.
UNION_TAG = "~"
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]

MAX_OBSTACLES = 16
#: k of an uncertain track's keep-out clearance + k sigma(t) (options.uncertainty_factor).
DEFAULT_UNCERTAINTY_FACTOR = 2.0
#: Largest options.max_wall_time (s).
MAX_WALL_TIME = MAX_SECONDS
MAX_TRACKING_STEPS = 200_000
#: Most samples of one obstacle track the schema takes (the setting AUVPLAN_MAX_TRACK_SAMPLES
#: may lower it; the body-size limit bounds it too).
MAX_TRACK_SAMPLES = 100_000


class State(StrictModel):
    """A full state: earth-frame pose (m, m, rad) and body-frame velocity (m/s, m/s, rad/s).
    With a frame, the position may be ``lat``, ``lon`` (degrees) instead of ``x``, ``y``."""

    x: Finite | None = None
    y: Finite | None = None
    lat: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False, strict=True)] | None = None
    lon: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False, strict=True)] | None = None
    psi: Finite = 0.0
    u: Finite = 0.0
    v: Finite = 0.0
    r: Finite = 0.0

    @model_validator(mode="after")
    def _one_position(self) -> State:
        local, chart = (self.x, self.y), (self.lat, self.lon)
        if any(v is not None for v in local) and any(v is not None for v in chart):
            raise ValueError("give the position as x and y or as lat and lon, not both")
        for pair, names in ((local, "x and y"), (chart, "lat and lon")):
            if (pair[0] is None) != (pair[1] is None):
                raise ValueError(f"give both {names}")
        if all(v is None for v in (*local, *chart)):
            raise ValueError("missing the position: x and y (or lat and lon with a frame)")
        return self

    def localise(self, frame: FrameIn | None, where: str) -> None:
        """Set x, y from lat, lon in ``frame`` (and drop lat, lon); ValueError naming
        ``where`` without a frame."""
        if self.lat is not None and self.lon is not None:
            self.x, self.y = localise(frame, self.lat, self.lon, where)
            self.lat = self.lon = None
        elif frame is not None and self.x is not None and self.y is not None:
            check_radius(self.x, self.y, where)

    def as_tuple(self) -> tuple[float, ...]:
        assert self.x is not None and self.y is not None, "a chart position is localised"
        return (self.x, self.y, self.psi, self.u, self.v, self.r)


class TrackIn(StrictModel):
    """An obstacle centre as samples: times t (s) and positions x, y (m), interpolated by a
    C1 cubic that is exact on straight-line motion (:mod:`solvers.motion.track`)."""

    t: Annotated[list[Finite], Field(min_length=2, max_length=MAX_TRACK_SAMPLES)] = Field(
        description="sample times (s), strictly increasing"
    )
    x: Annotated[list[Finite], Field(min_length=2, max_length=MAX_TRACK_SAMPLES)] | None = Field(
        default=None, description="x of the centre at each time (m)"
    )
    y: Annotated[list[Finite], Field(min_length=2, max_length=MAX_TRACK_SAMPLES)] | None = Field(
        default=None, description="y of the centre at each time (m)"
    )
    lat: Annotated[list[Finite], Field(min_length=2, max_length=MAX_TRACK_SAMPLES)] | None = Field(
        default=None, description="with a frame, instead of x and y: latitudes (degrees)"
    )
    lon: Annotated[list[Finite], Field(min_length=2, max_length=MAX_TRACK_SAMPLES)] | None = Field(
        default=None, description="with a frame, instead of x and y: longitudes (degrees)"
    )
    extrapolate: Literal["constant_velocity"] | None = Field(
        default=None,
        description="beyond the samples, continue at the end velocities (else a track that "
        "does not cover [0, T] is refused)",
    )
    end_velocity: tuple[Finite, Finite] | None = Field(
        default=None,
        description="(vx, vy) (m/s, x north, y east) at the last sample: the interpolant's "
        "slope there and the velocity beyond it (an AIS contact's course and speed)",
    )
    sigma: (
        Annotated[list[NonNegative], Field(min_length=2, max_length=MAX_TRACK_SAMPLES)] | None
    ) = Field(
        default=None,
        description="the positions' standard deviation at each time (m): the keep-out is "
        "clearance + k sigma(t), k = options.uncertainty_factor, sigma linear between times",
    )
    growth: NonNegative = Field(
        default=0.0, le=100.0, description="how fast sigma grows beyond the last sample (m/s)"
    )
    notes: Annotated[list[Annotated[str, Field(max_length=300)]], Field(max_length=64)] = Field(
        default_factory=list,
        description="remarks carried into the answer's warnings (what an AIS contact skipped)",
    )

    @model_validator(mode="after")
    def _samples(self) -> TrackIn:
        local = self.x is not None or self.y is not None
        chart = self.lat is not None or self.lon is not None
        if local == chart:
            raise ValueError("give the positions as x and y or as lat and lon (one pair)")
        for axis in ("x", "y") if local else ("lat", "lon"):
            if getattr(self, axis) is None:
                raise ValueError(f"missing the track's {axis}")
            if len(getattr(self, axis)) != len(self.t):
                raise ValueError(
                    f"the track has {len(self.t)} times but {len(getattr(self, axis))} {axis} "
                    "values; expected one of each per time"
                )
        if self.sigma is not None and len(self.sigma) != len(self.t):
            raise ValueError(
                f"the track has {len(self.t)} times but {len(self.sigma)} sigma values; "
                "expected one per time"
            )
        for i in range(1, len(self.t)):
            if not self.t[i] > self.t[i - 1]:
                raise ValueError(
                    f"the track's times must be strictly increasing: t[{i}] = {self.t[i]:g} s "
                    f"follows t[{i - 1}] = {self.t[i - 1]:g} s"
                )
        return self

    @property
    def extrapolates(self) -> bool:
        return self.extrapolate == CONSTANT_VELOCITY

    def localise(self, frame: FrameIn | None, where: str) -> None:
        """Set x, y from lat, lon in ``frame`` (and drop lat, lon); ValueError naming
        ``where`` without a frame or beyond its radius."""
        if self.lat is not None and self.lon is not None:
            if frame is None:
                raise ValueError(f"{where}: positions in lat/lon need a frame (frame.origin)")
            xs, ys = frame.frame().to_local(self.lat, self.lon)
            self.x, self.y, self.lat, self.lon = xs.tolist(), ys.tolist(), None, None
        if frame is not None and self.x is not None and self.y is not None:
            for k, (x, y) in enumerate(zip(self.x, self.y, strict=True)):
                check_radius(x, y, f"{where}.{k}")


class ObstacleMotionIn(Protocol):
    """An obstacle of /plan or of /obstacles as the motion code reads it: laws x and y, or a
    track."""

    @property
    def x(self) -> str | float | None: ...

    @property
    def y(self) -> str | float | None: ...

    @property
    def track(self) -> TrackIn | None: ...


class ObstacleIn(StrictModel):
    """A moving circular obstacle: centre (x(t), y(t)) as motion laws, or a sampled
    ``track``; keep-out radius."""

    name: Annotated[str, Field(min_length=1, max_length=64)] | None = Field(
        default=None, description="defaults to ob1, ob2, ... in list order"
    )
    x: str | Finite | None = Field(
        default=None, description="motion law in t, e.g. '2.1*t', or a number"
    )
    y: str | Finite | None = Field(
        default=None, description="motion law in t, e.g. '11 - 2.1*t', or a number"
    )
    track: TrackIn | None = Field(
        default=None, description="the centre as samples, instead of the laws x and y"
    )
    position: LatLon | None = Field(
        default=None, description="with a frame: a static centre on the chart, instead of x, y"
    )
    clearance: Positive = Field(description="minimum allowed centre distance a (m)")
    vessel: StrictBool | None = Field(default=None, description="a vessel the COLREGs apply to")

    def localise(self, frame: FrameIn | None, where: str) -> None:
        """Map a chart ``position`` or track into ``frame`` (ValueError naming ``where``)."""
        if self.position is not None:
            self.x, self.y = localise(frame, self.position.lat, self.position.lon, where)
            self.position = None
        if self.track is not None:
            self.track.localise(frame, f"{where}.track")

    @field_validator("x", "y")
    @classmethod
    def _law_compiles(cls, value: str | float | None) -> str | float | None:
        if value is not None:
            compile_law(value)  # raises MotionLawError (a ValueError) naming what and where
        return value

    @model_validator(mode="after")
    def _laws_or_track(self) -> ObstacleIn:
        if self.position is not None:
            if self.track is not None or self.x is not None or self.y is not None:
                raise ValueError("give one of the motion laws x and y, a track or a position")
            return self
        laws = (self.x is not None, self.y is not None)
        if self.track is not None and any(laws):
            raise ValueError("give either the motion laws x and y or a track, not both")
        if self.track is None and not all(laws):
            missing = " and ".join(a for a, given in zip("xy", laws, strict=True) if not given)
            raise ValueError(f"missing the motion law {missing} (or give a track instead)")
        return self


class Limits(StrictModel):
    """Symmetric actuator bounds |X| <= X (N), |Y| <= Y (N), |Z| <= Z (N m); null = none."""

    X: Positive | None = None
    Y: Positive | None = None
    Z: Positive | None = None


Triple = tuple[Finite, Finite, Finite]
PositiveTriple = tuple[Positive, Positive, Positive]
NonNegativeTriple = tuple[NonNegative, NonNegative, NonNegative]


class VehicleIn(StrictModel):
    """The general 3-DOF model: M = diag(mass), C(nu) from coriolis, D(nu) linear + quadratic."""

    mass: PositiveTriple
    coriolis: Triple = (0.0, 0.0, 0.0)
    linear_damping: NonNegativeTriple = (0.0, 0.0, 0.0)
    quadratic_damping: NonNegativeTriple = (0.0, 0.0, 0.0)


class Options(StrictModel):
    """Solver settings."""

    uncertainty_factor: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = Field(
        default=DEFAULT_UNCERTAINTY_FACTOR,
        description="k: an uncertain track's keep-out is clearance + k sigma(t) (0: the "
        "reported positions alone)",
    )

    nodes: Annotated[int, Field(ge=4, le=2000)] = Field(
        default=100, description="mesh intervals of the initial uniform mesh"
    )
    samples: Annotated[int, Field(ge=2, le=20001)] = Field(
        default=201, description="uniform output samples over [0, T], both ends included"
    )
    max_wall_time: Annotated[
        float, Field(gt=0, le=MAX_WALL_TIME, allow_inf_nan=False, strict=True)
    ] = Field(
        default=30.0,
        description=f"seconds for the whole plan, from the request's arrival (at most "
        f"{MAX_WALL_TIME:g}); past it the answer is time_limit with the best verified plan "
        "so far, within 1.5 x max_wall_time + 0.5 s",
    )
    scheme: Literal["hermite-simpson", "radau"] = Field(
        default="hermite-simpson",
        description="collocation scheme: Hermite-Simpson or Legendre-Gauss-Radau of degree 3",
    )
    max_starts: Annotated[int, Field(ge=1, le=64)] = Field(
        default=8, description="cap on initial guesses (straight line, detours either side)"
    )
    max_refinements: Annotated[int, Field(ge=0, le=10)] = Field(
        default=4, description="cap on verify -> refine mesh -> re-solve rounds"
    )
    dynamics_tolerance: Positive = Field(
        default=0.01, description="largest re-simulated position gap (m) of an optimal plan"
    )
    reuse_solutions: bool | Literal["scenario"] = Field(
        default=True,
        description="collocation: true: a request this worker planned before (same problem "
        "and options) is confirmed from the verified plan it ended with instead of searched "
        'again; the plan never depends on the worker\'s history. "scenario": also start '
        "from the worker's earlier solutions of the same scenario (horizon, limits, "
        "obstacles; start and goal may differ), one per homotopy class, warm: faster "
        "replanning, but the plan may depend on the worker's history "
        "(solver.history_dependent). false: neither",
    )
    screening: bool = Field(
        default=True,
        description="collocation: solve the initial guesses on a coarse mesh (a fifth of nodes, "
        "when nodes >= 50) and only the homotopy classes within 25 % of the best coarse "
        "objective on the full mesh",
    )
    segments: Annotated[int, Field(ge=2, le=1000)] = Field(
        default=40, description="indirect method: multiple-shooting segments"
    )
    substeps: Annotated[int, Field(ge=1, le=200)] = Field(
        default=12, description="indirect method: RK4 steps per shooting segment"
    )
    barrier_final: Annotated[float, Field(gt=0, le=1e-2, allow_inf_nan=False)] = Field(
        default=1e-5,
        description="indirect method: final relative weight of the obstacle barrier",
    )
    warm_start: Literal["collocation", "none"] = Field(
        default="collocation",
        description="indirect method: initial costates from the collocation multipliers, or "
        "a cold start from the straight line and zero costates",
    )
    ics_model: Annotated[str, Field(min_length=1, max_length=64)] | None = Field(
        default=None, description="method ics: the id of a ready model (POST /ics/models)"
    )
    polish: bool = Field(
        default=False,
        description="method ics: solve the BVP exactly from the prediction (Newton), verified",
    )
    colregs: StrictBool | ColregsIn = Field(
        default=False, description="the rules of the road for every vessel (or their settings)"
    )


class Offset(StrictModel):
    """An initial pose error of the tracked vehicle (m, m, rad)."""

    x: Finite = 0.0
    y: Finite = 0.0
    psi: Finite = 0.0


class TrackingIn(StrictModel):
    """Slotine-Li tracking (paper section 4) simulated on the plan."""

    bandwidth: Positive | tuple[Positive, Positive, Positive] = Field(
        default=8.5, description="Lambda, one number or per axis (the paper's 8.5)"
    )
    kd: Positive | tuple[Positive, Positive, Positive] = Field(
        default=(1.0, 1.0, 1.0), description="diagonal of K_d (the paper's identity)"
    )
    dt: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] = Field(
        default=0.014, description="RK4 and zero-order-hold step (s)"
    )
    reference: Literal["smooth", "ramps"] = Field(
        default="smooth",
        description="the plan's interpolant with exact derivatives, or the paper's ramps",
    )
    segments: Annotated[int, Field(ge=1, le=1000)] = Field(
        default=14, description="number of ramps of the 'ramps' reference (the paper's 14)"
    )
    plant: Literal["nerov"] | VehicleIn | None = Field(
        default=None, description="the simulated vehicle (model mismatch); null = the model"
    )
    initial_offset: Offset = Field(default_factory=Offset)
    current: Current | None = Field(
        default=None,
        description="the current the simulated vehicle meets, to test a mismatch; null = the "
        "request's current (the one the plan was made in)",
    )
    saturate: bool = Field(default=True, description="saturate the inputs at the request's limits")


Method = Literal["collocation", "indirect", "both", "ics"]
AVAILABLE_METHODS: tuple[str, ...] = ("collocation", "indirect", "both", "ics")


class Scenario(StrictModel):
    """Everything of a planning problem but its goal (also what an ICS model is trained for)."""

    frame: FrameIn | None = Field(
        default=None,
        description="a chart frame: positions may then be lat/lon, zones [lon, lat]; the plane "
        "is NED at the origin (x north, y east, m)",
    )
    start: State
    horizon: Positive = Field(description="T (s)")
    obstacles: Annotated[list[ObstacleIn], Field(max_length=MAX_OBSTACLES)] = Field(
        default_factory=list
    )
    limits: Limits = Field(default_factory=Limits)
    vehicle: Literal["nerov"] | VehicleIn = "nerov"

    @model_validator(mode="after")
    def _names(self) -> Scenario:
        for i, ob in enumerate(self.obstacles):
            if ob.name is None:
                ob.name = f"ob{i + 1}"
        return self

    @field_validator("start", "goal", check_fields=False)
    @classmethod
    def _state_on_chart(cls, value: State, info: ValidationInfo) -> State:
        value.localise(info.data.get("frame"), str(info.field_name))
        return value

    @field_validator("obstacles")
    @classmethod
    def _obstacles_on_chart(cls, value: list[ObstacleIn], info: ValidationInfo) -> list[ObstacleIn]:
        frame = info.data.get("frame")
        for i, ob in enumerate(value):
            ob.localise(frame, f"obstacles.{i}")
        return value


class HorizonRange(StrictModel):
    """A free arrival time: T is chosen in [min, max] (s), 0 < min <= max, finite."""

    min: Positive = Field(description="earliest arrival time (s)")
    max: Positive = Field(description="latest arrival time (s)")

    @field_validator("max")
    @classmethod
    def _ordered(cls, value: float, info: ValidationInfo) -> float:
        lower = info.data.get("min")
        if lower is not None and lower > value:
            raise ValueError(
                f"min exceeds max: expected min <= max, got min {lower:g} s > max {value:g} s"
            )
        return value


def _horizon_form(value: Any) -> str:
    """Which form a horizon is given in: an object is a range, anything else a number (so a
    bad value is judged against the one form it was meant as, not both)."""
    return f"{UNION_TAG}range" if isinstance(value, dict | HorizonRange) else f"{UNION_TAG}number"


#: A fixed horizon (s) or a range; its errors name ``horizon`` or ``horizon.min``/``.max``.
Horizon = Annotated[
    Annotated[Positive, Tag(f"{UNION_TAG}number")]
    | Annotated[HorizonRange, Tag(f"{UNION_TAG}range")],
    Discriminator(_horizon_form),
]


class PlanRequest(Scenario):
    """A planning problem. Only start, goal and horizon are required."""

    # a free arrival time (docs/guide/requests.md): a range instead of a number
    horizon: Horizon = Field(  # type: ignore[assignment]
        description='T (s), or {"min": a, "max": b}: T is chosen in [a, b] to minimise '
        "the objective + time_weight * T"
    )
    time_weight: NonNegative = Field(
        default=0.0,
        description="the objective's price of one second of mission (N^2 s per s, e.g. a "
        "hotel load): energy.total_cost = objective + time_weight * T. With a horizon range "
        "and time_weight 0 the range's upper end is taken (energy falls as T grows)",
    )
    goal: State
    current: AnyCurrent | None = Field(
        default=None,
        description="the water's velocity V_c(x, y, t) in the earth frame (m/s): components, "
        'an uploaded forecast {"dataset": id, ...} or an inline {"grid": ...}; null = still '
        "water. The states u, v, r (start and goal too) are over ground",
    )
    method: Method = "both"
    options: Options = Field(default_factory=Options)
    tracking: TrackingIn | None = None
    zones: Annotated[list[ZoneIn], Field(max_length=MAX_ZONES)] = Field(
        default_factory=list,
        description="static polygons to keep out of (GeoJSON; [lon, lat] with a frame)",
    )
    region: RegionIn | None = Field(
        default=None, description="the operating region the whole plan stays inside"
    )
    contacts: Annotated[list[ContactIn], Field(max_length=MAX_OBSTACLES)] = Field(
        default_factory=list,
        description="vessels known from raw AIS sentences (needs a frame): each becomes a "
        "track obstacle, continued at its last report's course and speed",
    )

    @field_validator("contacts")
    @classmethod
    def _contacts_on_chart(cls, value: list[ContactIn], info: ValidationInfo) -> list[ContactIn]:
        frame = info.data.get("frame")
        if value and frame is None:
            raise ValueError("AIS positions are latitudes and longitudes: give frame.origin")
        for i, contact in enumerate(value):
            assert frame is not None
            contact.locate(frame.frame(), f"contacts.{i}")
        return value

    @model_validator(mode="after")
    def _contacts_as_tracks(self) -> PlanRequest:
        """Each contact becomes a track obstacle (then ``contacts`` is emptied, so a request
        validated again, a job's, is the same)."""
        taken = {ob.name for ob in self.obstacles}
        if len(self.obstacles) + len(self.contacts) > MAX_OBSTACLES:
            raise ValueError(f"contacts: at most {MAX_OBSTACLES} obstacles and contacts in all")
        for i, contact in enumerate(self.contacts):
            name = contact.name or f"contact{i + 1}"
            if name in taken:
                raise ValueError(f"contacts.{i}.name: the name {name!r} is already used")
            taken.add(name)
            tr = contact.track
            track = TrackIn(t=tr.t, x=tr.x, y=tr.y, extrapolate="constant_velocity",
                            end_velocity=tr.end_velocity, notes=tr.notes, sigma=tr.sigma,
                            growth=tr.growth)  # fmt: skip
            ob = ObstacleIn(name=name, track=track, clearance=contact.clearance, vessel=True)
            self.obstacles.append(ob)
        self.contacts = []
        return self

    @model_validator(mode="after")
    def _zone_names(self) -> PlanRequest:
        for i, zone in enumerate(self.zones):
            if zone.name is None:
                zone.name = f"zone{i + 1}"
        return self

    @model_validator(mode="after")
    def _free_horizon_method(self) -> PlanRequest:
        if self.free_horizon and self.method == "ics":
            raise ValueError(
                "horizon: a range (a free arrival time) is not available with method 'ics' "
                "(a model is trained for one horizon); give a number"
            )
        return self

    @model_validator(mode="after")
    def _current_method(self) -> PlanRequest:
        if self.current is not None and self.method == "ics":
            raise ValueError(
                "current: not available with method 'ics' (its models are trained in still "
                "water); use 'collocation', 'indirect' or 'both'"
            )
        return self

    @model_validator(mode="after")
    def _tracking_steps(self) -> PlanRequest:
        horizon = self.horizon_upper
        if self.tracking is not None and horizon / self.tracking.dt > MAX_TRACKING_STEPS:
            raise ValueError(
                f"tracking.dt: {self.tracking.dt} s gives more than {MAX_TRACKING_STEPS} steps "
                f"over the horizon of {horizon} s"
            )
        return self

    @property
    def free_horizon(self) -> bool:
        """Whether the arrival time is free (``horizon`` a range)."""
        return isinstance(self.horizon, HorizonRange)

    @property
    def horizon_bounds(self) -> tuple[float, float]:
        """(a, b): the range of the arrival time (s); (T, T) for a fixed horizon."""
        h = self.horizon
        return (h.min, h.max) if isinstance(h, HorizonRange) else (h, h)

    @property
    def horizon_upper(self) -> float:
        """T for a fixed horizon (or a request set to its chosen T), the range's upper end
        otherwise (s): what the motion laws are proven on."""
        return self.horizon_bounds[1]

    def at_horizon(self, horizon: float) -> PlanRequest:
        """This request with the arrival time fixed at ``horizon`` (s)."""
        return self.model_copy(update={"horizon": float(horizon)})
