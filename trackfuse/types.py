"""The data types that the detectors, tracker, phone matcher and predictor share.

Everything is arrays (supervision-style): one frame is one object, boxes are rows, and
loops over boxes are numpy operations. Constructors validate and name the wrong field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse import boxes as bx
from trackfuse.channels import N_FTM, N_IMU, PHONE_CHANNELS


class State(IntEnum):
    """A track's visibility at one frame."""

    OBSERVED = 0  # matched to a detection
    OCCLUDED = 1  # predicted inside the image, but no detection matched
    OUT_OF_VIEW = 2  # predicted outside the image

    @property
    def label(self) -> str:
        return self.name.lower()

    @classmethod
    def parse(cls, text: str) -> State:
        try:
            return cls[text.strip().upper()]
        except KeyError:
            raise ValueError(
                f"unknown state {text!r}; expected one of {[s.label for s in cls]}"
            ) from None


class Source(IntEnum):
    """Where a track's box at one frame came from."""

    DETECTED = 0  # the matched detection
    KALMAN = 1  # the motion model's prediction
    PREDICTED = 2  # a gap filler (interpolation, smoothing, LTrajDiff)

    @property
    def label(self) -> str:
        return self.name.lower()

    @classmethod
    def parse(cls, text: str) -> Source:
        try:
            return cls[text.strip().upper()]
        except KeyError:
            raise ValueError(
                f"unknown source {text!r}; expected one of {[s.label for s in cls]}"
            ) from None


def _float_array(
    name: str, value: ArrayLike, shape_tail: tuple[int, ...], n: int | None
) -> NDArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and shape_tail and arr.size == 0:
        arr = arr.reshape(0, *shape_tail)
    want_ndim = 1 + len(shape_tail)
    if arr.ndim != want_ndim or arr.shape[1:] != shape_tail or (n is not None and len(arr) != n):
        want = ("N" if n is None else str(n), *map(str, shape_tail))
        raise ValueError(f"{name} must have shape ({', '.join(want)}), got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Detections:
    """One frame's detections as aligned arrays.

    Attributes:
        boxes: (N, 4) xyxy pixels, finite, x2 >= x1 and y2 >= y1.
        scores: (N,) detector confidence, finite (any scale; MOT15 files use 0-100).
        classes: (N,) int class ids (0 = person for trackfuse's own detectors; -1 unknown).
        depth: (N,) metres along the optical axis, NaN where unknown.
    """

    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    classes: NDArray[np.int64] = field(default=None)  # type: ignore[assignment]
    depth: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        b = _float_array("Detections.boxes", self.boxes, (4,), None)
        n = len(b)
        s = _float_array("Detections.scores", self.scores, (), n)
        c = (
            np.full(n, -1, dtype=np.int64)
            if self.classes is None
            else np.asarray(self.classes, dtype=np.int64).reshape(-1)
        )
        d = (
            np.full(n, np.nan)
            if self.depth is None
            else _float_array("Detections.depth", self.depth, (), n)
        )
        if len(c) != n:
            raise ValueError(f"Detections.classes must have shape ({n},), got {c.shape}")
        if not np.isfinite(b).all():
            bad = int(np.flatnonzero(~np.isfinite(b).all(axis=1))[0])
            raise ValueError(f"Detections.boxes row {bad} is not finite: {b[bad].tolist()}")
        if (b[:, 2] < b[:, 0]).any() or (b[:, 3] < b[:, 1]).any():
            bad = int(np.flatnonzero((b[:, 2] < b[:, 0]) | (b[:, 3] < b[:, 1]))[0])
            raise ValueError(f"Detections.boxes row {bad} has negative size: {b[bad].tolist()}")
        if not np.isfinite(s).all():
            bad = int(np.flatnonzero(~np.isfinite(s))[0])
            raise ValueError(f"Detections.scores[{bad}] is not finite: {s[bad]}")
        if (d[np.isfinite(d)] <= 0).any():
            raise ValueError("Detections.depth must be positive metres or NaN")
        for name, arr in (("boxes", b), ("scores", s), ("classes", c), ("depth", d)):
            object.__setattr__(self, name, arr)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros((0, 4)), np.zeros(0))

    @classmethod
    def from_tlwh(
        cls,
        tlwh: ArrayLike,
        scores: ArrayLike,
        classes: ArrayLike | None = None,
        depth: ArrayLike | None = None,
    ) -> Detections:
        """Build from [left, top, width, height] boxes (N, 4), as MOTChallenge files store them."""
        t = np.asarray(tlwh, dtype=np.float64).reshape(-1, 4)
        return cls(bx.tlwh_to_xyxy(t), scores, classes, depth)

    @classmethod
    def concatenate(cls, parts: list[Detections]) -> Detections:
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.boxes for p in parts]),
            np.concatenate([p.scores for p in parts]),
            np.concatenate([p.classes for p in parts]),
            np.concatenate([p.depth for p in parts]),
        )

    # -- access ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.boxes)

    def __getitem__(self, index: ArrayLike | slice | int) -> Detections:
        """Slice by boolean mask, index array, slice or int (an int keeps a 1-row Detections)."""
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        return Detections(
            self.boxes[index], self.scores[index], self.classes[index], self.depth[index]
        )

    @property
    def tlwh(self) -> NDArray[np.float64]:
        """(N, 4) [left, top, width, height] pixels."""
        return bx.xyxy_to_tlwh(self.boxes)

    @property
    def layouts(self) -> NDArray[np.float64]:
        """(N, 5) [cx, cy, w, h, depth] (depth NaN where unknown)."""
        return bx.xyxy_to_layout(self.boxes, self.depth)

    def with_depth(self, depth: ArrayLike) -> Detections:
        return Detections(self.boxes, self.scores, self.classes, depth)

    # -- roboflow supervision interop (supervision is optional, imported on use) ----------
    @classmethod
    def from_supervision(
        cls, detections: object, *, depth_key: str = "depth_m", default_score: float = 1.0
    ) -> Detections:
        """From a `supervision.Detections`: xyxy -> boxes, confidence -> scores
        (`default_score` where it is None, as for ground truth), class_id -> classes (-1 where
        None), `data[depth_key]` -> depth in metres (NaN where absent; NaN, 0 and below are
        unknown). tracker_id, mask, the other `data` entries and metadata are not kept: these
        are detections before tracking (the tracker assigns its own ids).

        Raises:
            ImportError: supervision is not installed. TypeError: not a supervision.Detections.
            ValueError: as the constructor (e.g. a NaN confidence, names the field).
        """
        sv = _supervision()
        if not isinstance(detections, sv.Detections):
            raise TypeError(
                f"from_supervision expects a supervision.Detections, got {type(detections)}"
            )
        xyxy = np.asarray(detections.xyxy, dtype=np.float64).reshape(-1, 4)
        n = len(xyxy)
        conf = detections.confidence
        scores = np.full(n, float(default_score)) if conf is None else conf
        depth = None
        if depth_key in detections.data:
            depth = np.asarray(detections.data[depth_key], dtype=np.float64).reshape(-1)
            depth = np.where(depth > 0, depth, np.nan)  # NaN, 0, negative: unknown
        return cls(xyxy, scores, detections.class_id, depth)

    def to_supervision(
        self, *, tracker_id: ArrayLike | None = None, depth_key: str = "depth_m"
    ) -> object:
        """As a `supervision.Detections`: boxes -> xyxy, scores -> confidence, classes ->
        class_id (-1 stays -1: unknown), depth -> `data[depth_key]` (metres, NaN where
        unknown; `from_supervision` reads it back). `tracker_id`: optional (N,) ints, e.g. a
        `FrameTracks`' ids for `Detections(ft.boxes, ft.scores).to_supervision(tracker_id=
        ft.ids)`.

        Raises:
            ImportError: supervision is not installed. ValueError: tracker_id of another length.
        """
        sv = _supervision()
        tid = None
        if tracker_id is not None:
            tid = np.asarray(tracker_id, dtype=np.int64).reshape(-1)
            if len(tid) != len(self):
                raise ValueError(f"tracker_id must have shape ({len(self)},), got {tid.shape}")
        return sv.Detections(
            xyxy=self.boxes.copy(),
            confidence=self.scores.copy(),
            class_id=self.classes.copy(),
            tracker_id=tid,
            data={depth_key: self.depth.copy()},
        )


def _supervision():  # noqa: ANN202  (the supervision module, optional)
    try:
        import supervision
    except ImportError as exc:
        raise ImportError(
            "Detections.from_supervision / .to_supervision need roboflow's supervision package, "
            "which trackfuse does not depend on: pip install supervision"
        ) from exc
    return supervision


@dataclass(frozen=True, eq=False)
class PhoneFrame:
    """One frame's phone readings, resampled onto the frame time.

    Attributes:
        t: frame time, seconds on the camera clock.
        ids: (P,) phone ids (str).
        imu: (P, 19) IMU19 channels (trackfuse.channels.IMU_CHANNELS), NaN where missing.
        ftm: (P, 2) [range_m, std_m], NaN where missing.
        rssi: (P,) dBm, NaN where missing.
        wifi_age: (P,) seconds since the Wi-Fi reading that `ftm`/`rssi` hold (0 when
            interpolated or exactly on time; NaN where nothing is known).
    """

    t: float
    ids: NDArray[np.str_]
    imu: NDArray[np.float64]
    ftm: NDArray[np.float64]
    rssi: NDArray[np.float64]
    wifi_age: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, dtype=str).reshape(-1)
        p = len(ids)
        if len(set(ids.tolist())) != p:
            raise ValueError(f"PhoneFrame.ids must be unique, got {ids.tolist()}")
        imu = _float_array("PhoneFrame.imu", self.imu, (N_IMU,), p)
        ftm = _float_array("PhoneFrame.ftm", self.ftm, (N_FTM,), p)
        rssi = _float_array("PhoneFrame.rssi", self.rssi, (), p)
        age = (
            np.zeros(p)
            if self.wifi_age is None
            else _float_array("PhoneFrame.wifi_age", self.wifi_age, (), p)
        )
        if not np.isfinite(self.t):
            raise ValueError(f"PhoneFrame.t must be finite, got {self.t}")
        for name, arr in (
            ("ids", ids),
            ("imu", imu),
            ("ftm", ftm),
            ("rssi", rssi),
            ("wifi_age", age),
        ):
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "t", float(self.t))

    @classmethod
    def empty(cls, t: float = 0.0) -> PhoneFrame:
        return cls(
            t, np.zeros(0, dtype=str), np.zeros((0, N_IMU)), np.zeros((0, N_FTM)), np.zeros(0)
        )

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: ArrayLike | slice | int) -> PhoneFrame:
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        return PhoneFrame(
            self.t,
            self.ids[index],
            self.imu[index],
            self.ftm[index],
            self.rssi[index],
            self.wifi_age[index],
        )

    def features(self) -> NDArray[np.float64]:
        """(P, 22) per-phone features in trackfuse.channels.PHONE_CHANNELS order."""
        return np.concatenate([self.imu, self.ftm, self.rssi[:, None]], axis=1)

    def index_of(self, phone_id: str) -> int:
        hits = np.flatnonzero(self.ids == phone_id)
        if len(hits) == 0:
            raise KeyError(f"phone {phone_id!r} not in this frame (have {self.ids.tolist()})")
        return int(hits[0])


assert len(PHONE_CHANNELS) == N_IMU + N_FTM + 1


@dataclass(eq=False)
class Track:
    """One track's whole history.

    Attributes:
        id: the tracker's id (positive int).
        frames: (F,) frame numbers (1-based), strictly increasing.
        layouts: (F, 5) [cx, cy, w, h, depth] (depth NaN where unknown).
        scores: (F,) detection score where detected, else the last detected score.
        states: (F,) int8 `State` codes.
        sources: (F,) int8 `Source` codes.
        phone_id: the phone matched to this track as a whole, or None (offline: the
            track-wide decision, which the joins and the heading calibration use; the phone
            of each frame is `phone_rows()`, and read back from tracks.csv it is the most
            frequent per-frame one).
        spread: optional (F, 5) per-frame standard deviation of a predicted layout.
        phones: optional (F,) str, the phone of each frame ("" none), where it varies along
            the track (`Pipeline.finish` labels each window of a track with the phone the
            phone paths put there, `association.phone_paths.label_windows`); None: every
            frame carries `phone_id`. `phone_rows()` gives the per-frame ids either way.
    """

    id: int
    frames: NDArray[np.int64]
    layouts: NDArray[np.float64]
    scores: NDArray[np.float64]
    states: NDArray[np.int8]
    sources: NDArray[np.int8]
    phone_id: str | None = None
    spread: NDArray[np.float64] | None = None
    phones: NDArray[np.object_] | None = None

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.int64).reshape(-1)
        f = len(self.frames)
        self.layouts = _float_array("Track.layouts", self.layouts, (5,), f)
        self.scores = _float_array("Track.scores", self.scores, (), f)
        self.states = np.asarray(self.states, dtype=np.int8).reshape(-1)
        self.sources = np.asarray(self.sources, dtype=np.int8).reshape(-1)
        if len(self.states) != f or len(self.sources) != f:
            raise ValueError(f"Track.states and Track.sources must have shape ({f},)")
        if f > 1 and (np.diff(self.frames) <= 0).any():
            raise ValueError(f"Track {self.id}: frames must be strictly increasing")
        if not set(np.unique(self.states).tolist()) <= {s.value for s in State}:
            raise ValueError(f"Track {self.id}: unknown state codes {np.unique(self.states)}")
        if not set(np.unique(self.sources).tolist()) <= {s.value for s in Source}:
            raise ValueError(f"Track {self.id}: unknown source codes {np.unique(self.sources)}")
        if self.spread is not None:
            self.spread = _float_array("Track.spread", self.spread, (5,), f)
        if self.phones is not None:
            ph = np.asarray(self.phones, dtype=object).reshape(-1)
            if len(ph) != f:
                raise ValueError(f"Track {self.id}: phones must have shape ({f},), got {ph.shape}")
            self.phones = np.where(np.equal(ph, None), "", ph).astype(str).astype(object)

    def phone_rows(self) -> NDArray[np.object_]:
        """(F,) the phone id of every frame ("" where none): `phones`, else `phone_id`."""
        if self.phones is not None:
            return self.phones
        return np.full(len(self.frames), self.phone_id or "", dtype=object)

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def mask(self) -> NDArray[np.bool_]:
        """(F,) True where the camera saw the track (state observed)."""
        return self.states == State.OBSERVED

    @property
    def boxes(self) -> NDArray[np.float64]:
        """(F, 4) xyxy pixels."""
        return bx.layout_to_xyxy(self.layouts)


#: the kinds of join the pipeline logs, in report order
JOIN_KINDS = ("reid", "ghost", "phone", "motion")


@dataclass(frozen=True)
class Join:
    """One join: `track_id` took over `joined_id`'s piece (or the reverse for a
    re-identification, where the young track `joined_id` takes the old id `track_id`).

    Attributes:
        kind: one of `JOIN_KINDS`.
        track_id: the id both pieces carry after the join (frames before `end_frame`).
        joined_id: the id the later piece had before the join.
        end_frame: last observed frame of the earlier piece before the join (1-based).
        start_frame: first frame of the later piece (> end_frame; a re-identified young
            track's birth frame).
        phone_id: the phone behind a phone join ("" for motion joins).
    """

    kind: str
    track_id: int
    joined_id: int
    end_frame: int
    start_frame: int
    phone_id: str = ""
