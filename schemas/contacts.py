"""AIS contacts of a request: raw ``!AIVDM``/``!AIVDO`` sentences decoded by pyais into the
positions of a track (docs/guide/obstacles.md, "Contacts from AIS").

A contact is ``{"name", "ais": [{"t", "sentence"}], "clearance"}``: ``t`` is when the sentence
was received, in the plan's seconds (negative before the plan starts; AIS reports carry only a
UTC second, so the receiver's clock is the one that counts). Position reports of types 1, 2,
3 (Class A), 18 and 19 (Class B) give a position, speed and course over ground and the
position-accuracy flag; a message in several sentences (consecutive entries, one sequence id)
is joined and timed by its last part.

What is wrong with a sentence is either the client's (a 422 naming the contact and the
sentence index) or the radio's (skipped, with a warning in the answer, as long as one
position report remains):

* 422: a sentence that is not NMEA at all; times that do not increase; reports of more than
  one vessel (MMSI); no position report left; a single report without speed and course;
* skipped: a bad checksum, a message type without a position, a position "not available"
  (91 deg latitude, 181 deg longitude), a message missing some of its parts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any

from pyais import NMEAMessage
from pyais.exceptions import AISBaseException
from pydantic import Field, PrivateAttr, model_validator

from schemas.base import StrictModel
from schemas.chart import check_radius
from solvers.model.frame import Frame

Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]

#: Message types that report a position (ITU-R M.1371: Class A 1-3, Class B 18 and 19).
POSITION_TYPES = (1, 2, 3, 18, 19)
#: Most sentences of one contact.
MAX_SENTENCES = 2000
KNOT = 1852.0 / 3600.0  # m/s
#: AIS "not available" values: latitude 91, longitude 181 (deg), speed 102.3 kn, course 360.
LAT_NA, LON_NA, SPEED_NA, COURSE_NA = 91.0, 181.0, 102.3, 360.0
#: A report's position sigma (m) by its accuracy flag: high (< 10 m at 95 %, DGNSS) and low
#: (> 10 m; taken as 25 m at 95 %); a 2-D normal error's 95 % radius is 2.45 sigma.
SIGMA_ACCURATE = 10.0 / 2.45
SIGMA_INACCURATE = 25.0 / 2.45
#: How fast (m/s) a contact's sigma grows beyond its last report, by default: its course and
#: speed over ground are known to 0.1 deg and 0.1 kn, a turn or a change of speed is not.
DEFAULT_GROWTH = 0.1


class AisSentence(StrictModel):
    """One received sentence and its reception time."""

    t: Finite = Field(description="when it was received (s, the plan's clock; < 0 before)")
    sentence: Annotated[str, Field(min_length=1, max_length=100)] = Field(
        description='a raw NMEA 0183 AIS sentence, e.g. "!AIVDM,1,1,,A,13m62@...,0*22"'
    )


@dataclass(frozen=True)
class Report:
    """A decoded position report: time (s), position (deg), speed over ground (m/s) and course
    over ground (deg true), None where not available; ``accurate``: the accuracy flag (< 10 m)."""

    index: int
    t: float
    lat: float
    lon: float
    speed: float | None
    course: float | None
    accurate: bool


@dataclass(frozen=True)
class Decoded:
    """A contact's usable reports, in time order, and what was skipped (warnings)."""

    mmsi: int
    reports: tuple[Report, ...]
    skipped: tuple[str, ...]


class ContactIn(StrictModel):
    """A vessel known from its AIS reports: a track obstacle (a keep-out circle about the
    reported positions, continued at the last report's course and speed)."""

    name: Annotated[str, Field(min_length=1, max_length=64)] | None = Field(
        default=None, description="defaults to contact1, contact2, ... in list order"
    )
    ais: Annotated[list[AisSentence], Field(min_length=1, max_length=MAX_SENTENCES)]
    clearance: Positive = Field(description="minimum allowed centre distance (m)")
    sigma: NonNegative | None = Field(
        default=None,
        le=1000.0,
        description="the reported positions' standard deviation (m); default from each "
        "report's accuracy flag (4.08 m high, 10.2 m low)",
    )
    growth: NonNegative = Field(
        default=DEFAULT_GROWTH,
        le=100.0,
        description="how fast sigma grows beyond the last report (m/s)",
    )
    _decoded: Decoded | None = PrivateAttr(default=None)
    _track: ContactTrack | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _decode(self) -> ContactIn:
        self._decoded = decode_contact(self.ais)
        return self

    @property
    def decoded(self) -> Decoded:
        assert self._decoded is not None  # set by the validator
        return self._decoded

    def locate(self, frame: Frame, where: str) -> None:
        """Make the contact's track in ``frame``; ValueError naming ``where`` and the sentence
        for a position beyond the frame's radius."""
        track = contact_track(self.decoded, frame, self.sigma, self.growth)
        for r, x, y in zip(self.decoded.reports, track.x, track.y, strict=False):
            check_radius(x, y, f"{where}.ais[{r.index}]")
        self._track = track

    @property
    def track(self) -> ContactTrack:
        assert self._track is not None  # set by PlanRequest's validator (locate)
        return self._track


def _parse(k: int, sentence: str) -> NMEAMessage:
    try:
        return NMEAMessage.from_string(sentence)
    except (AISBaseException, ValueError, IndexError, TypeError, KeyError) as exc:
        raise ValueError(f"ais[{k}].sentence: not an AIS NMEA sentence ({exc})") from None


def _groups(ais: list[AisSentence]) -> tuple[list[tuple[int, list[NMEAMessage]]], list[str]]:
    """The messages: (index of the first part, its parts), and the skipped parts' warnings."""
    out: list[tuple[int, list[NMEAMessage]]] = []
    skipped: list[str] = []
    pending: list[tuple[int, NMEAMessage]] = []
    for k, item in enumerate(ais):
        msg = _parse(k, item.sentence)
        if not msg.is_valid:
            skipped.append(f"ais[{k}]: bad checksum, skipped")
            continue
        if msg.frag_cnt <= 1:
            out.append((k, [msg]))
            continue
        if pending and (msg.frag_num != len(pending) + 1 or msg.seq_id != pending[0][1].seq_id):
            skipped.append(f"ais[{pending[0][0]}]: a message missing some of its parts, skipped")
            pending = []
        if msg.frag_num != len(pending) + 1:
            skipped.append(f"ais[{k}]: a part of a message without its first part, skipped")
            continue
        pending.append((k, msg))
        if msg.frag_num == msg.frag_cnt:
            out.append((pending[0][0], [m for _, m in pending]))
            pending = []
    if pending:
        skipped.append(f"ais[{pending[0][0]}]: a message missing some of its parts, skipped")
    return out, skipped


def _available(value: Any, na: float) -> float | None:
    return None if value is None or float(value) >= na else float(value)


def decode_contact(ais: list[AisSentence]) -> Decoded:
    """A contact's sentences decoded (see the module docstring); ValueError naming the
    sentence index (``ais[k]``) for what is the client's to mend."""
    groups, skipped = _groups(ais)
    reports: list[Report] = []
    mmsi: int | None = None
    last_t = -math.inf
    for k, parts in groups:
        t = ais[k + len(parts) - 1].t
        if not t > last_t:
            raise ValueError(
                f"ais[{k + len(parts) - 1}].t: times must increase: {t:g} s follows {last_t:g} s"
            )
        last_t = t
        try:
            msg = parts[0] if len(parts) == 1 else NMEAMessage.assemble_from_iterable(parts)
            data: dict[str, Any] = dict(msg.decode().asdict())
        except (AISBaseException, ValueError, IndexError, TypeError, KeyError) as exc:
            skipped.append(f"ais[{k}]: not decodable ({exc}), skipped")
            continue
        kind = int(data.get("msg_type") or 0)
        if kind not in POSITION_TYPES:
            skipped.append(f"ais[{k}]: message type {kind} carries no position, skipped")
            continue
        if not isinstance(data.get("mmsi"), int):
            skipped.append(f"ais[{k}]: a type {kind} message too short to decode, skipped")
            continue
        if mmsi is not None and data["mmsi"] != mmsi:
            raise ValueError(f"ais[{k}]: MMSI {data['mmsi']} after {mmsi}: a contact is one vessel")
        mmsi = int(data["mmsi"])
        lat, lon = data.get("lat"), data.get("lon")
        if lat is None or lon is None or abs(lat) > 90 or abs(lon) > 180:
            skipped.append(f"ais[{k}]: position not available (lat {lat}, lon {lon}), skipped")
            continue
        speed = _available(data.get("speed"), SPEED_NA)
        course = _available(data.get("course"), COURSE_NA)
        reports.append(
            Report(
                k,
                t,
                float(lat),
                float(lon),
                None if speed is None else speed * KNOT,
                course,
                bool(data.get("accuracy")),
            )
        )
    if not reports:
        why = "; ".join(skipped) or "none given"
        raise ValueError(f"ais: no position report left to make a track ({why})")
    if len(reports) == 1 and (reports[0].speed is None or reports[0].course is None):
        raise ValueError(
            f"ais[{reports[0].index}]: a single report without speed and course over ground "
            "cannot be predicted"
        )
    assert mmsi is not None
    return Decoded(mmsi, tuple(reports), tuple(skipped))


#: How far ahead (s) a single report is continued to make a track's second sample.
SINGLE_REPORT_STEP = 60.0


@dataclass(frozen=True)
class ContactTrack:
    """A contact as a track in a frame's plane: times (s), x, y (m), the velocity (m/s) beyond
    the last report (None: the track's own end velocity), sigma (m) per time and its growth
    (m/s) beyond, and the notes for the answer."""

    t: list[float]
    x: list[float]
    y: list[float]
    end_velocity: tuple[float, float] | None
    notes: list[str]
    sigma: list[float]
    growth: float


def contact_track(
    decoded: Decoded, frame: Frame, sigma: float | None = None, growth: float = DEFAULT_GROWTH
) -> ContactTrack:
    """The track of a decoded contact in ``frame``: its reports' positions, and beyond the
    last one its course and speed over ground (course true, turned into the plane's grid by
    the meridian convergence there)."""
    reports = decoded.reports
    lat = [r.lat for r in reports]
    lon = [r.lon for r in reports]
    xs, ys = frame.to_local(lat, lon)
    t, x, y = [r.t for r in reports], xs.tolist(), ys.tolist()
    sigmas = [
        sigma if sigma is not None else SIGMA_ACCURATE if r.accurate else SIGMA_INACCURATE
        for r in reports
    ]
    last = reports[-1]
    notes = list(decoded.skipped)
    velocity: tuple[float, float] | None = None
    if last.speed is not None and last.course is not None:
        gamma = float(frame.convergence([last.lat], [last.lon])[0])
        azimuth = math.radians(last.course) - gamma
        velocity = (last.speed * math.cos(azimuth), last.speed * math.sin(azimuth))
    else:
        notes.append(
            f"ais[{last.index}]: the last report has no speed or course over ground; the track "
            "is continued at its own end velocity"
        )
    if len(reports) == 1:
        assert velocity is not None  # decode_contact refuses a single report without them
        t.append(last.t + SINGLE_REPORT_STEP)
        x.append(x[0] + velocity[0] * SINGLE_REPORT_STEP)
        y.append(y[0] + velocity[1] * SINGLE_REPORT_STEP)
        sigmas.append(sigmas[0] + growth * SINGLE_REPORT_STEP)
    return ContactTrack(t, x, y, velocity, notes, sigmas, growth)
