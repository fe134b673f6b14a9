"""Re-linking a person who comes back to the track they left with, by their phone's dead reckoning.

While a phone owner is out of the image (or hidden too long for the tracker's lost-track
buffer), the camera has nothing to follow, but the phone keeps walking: its calibrated heading
(`trackfuse.heading`: the phone's compass heading minus its offset, the direction of walking on
the camera's ground plane) and its gait (the vertical bounce of the steps) say where its owner
goes. `GhostRelinker` keeps, for every hidden track that holds a phone, a *ghost*: the person's
ground position dead-reckoned from the last box the camera saw (its feet through the ground
plane, `trackfuse.heading.track_ground`), at the speed they walked at while seen, with a
position uncertainty that grows with the seconds walked blind. When a young track is born
after the ghost's exit and its feet are within `RelinkConfig.gate_sigmas` of exactly one ghost,
and no other young track is in that ghost's gate (an ambiguous ghost waits), the young
track takes the old id at once (`trackfuse.tracker.Tracker.relink`): the person's first boxes
back in view already carry the id they left with, instead of waiting the seconds of phone
evidence the matcher's re-identification needs. (Also needed: the direction of walking
since birth within `max_turn_deg` of the phone's bearing, its pace within
`max_speed_diff_mps` of the ghost's, a compatible FTM range, the phone's
evidence already leaning to the young track by `min_margin`, and no older post-exit track in
the ghost's gate; `RelinkConfig`.)

The ghost is the online extension (`PipelineConfig.extend_hidden`) carried on past the end of
its window, in ground coordinates; the pipeline runs it with the extension and the heading
calibration when asked (`PipelineConfig.relink_ghosts`, off by default: on unseen simulated
scenes a quarter to a half of its joins were a stranger who came back along the owner's path;
docs/heading.md, "Back in view"). A ghost needs a trusted bearing: where the phone
has none, it grows as a disk (walking speed x seconds), and it stops relinking after
`RelinkConfig.max_blind_s` seconds without one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trackfuse.config import Config, bounded

__all__ = ["Ghost", "GhostRelinker", "RelinkConfig"]

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class RelinkConfig(Config):
    """What a ghost may re-link (`GhostRelinker`).

    Attributes:
        max_age_s: a ghost lives this many seconds after its track's last observed box. Longer
            re-links later returns, with wider gates (more chance of joining two people).
        window_s: a young track may be re-linked this long after its birth. The pipeline's
            `lag_frames` (1 s at 10 Hz) is how late a re-link still renames the frames it
            has not emitted yet; a longer window re-links more, later.
        gate_sigmas: a young track's feet within this many ghost sigmas (and `max_gate_m`)
            of a ghost are a candidate pair. Wider finds more returns and joins more strangers.
        max_gate_m: the gate's cap, metres, however uncertain the ghost.
        range_sigmas: a pair whose phone's FTM range is more than this many stds from the
            young track's camera range (`PhoneMatcher.range_z`) is out. Lower rejects more
            strangers near the ghost, and more returns whose range reads long (NLOS).
        edge_margin_frac: a box is at the image's edge when it lies within this many box
            widths of a border. Only tracks whose last seen box is at the edge get a ghost
            (they walked out of the image; a person hidden inside it is the tracker's and the
            phone matcher's to find again), and only young tracks born at the edge may take
            one. Wider lets more occlusions and mid-image births in, the source of most wrong
            joins; 0 needs the box to touch the border.
        max_turn_deg: a young track walks in the direction its ghost's phone says (its ground
            displacement since birth against the phone's bearing) within this many degrees,
            or the pair is out. The person who walked out and comes back walks the way
            their phone points; a stranger entering near the ghost mostly does not. Wider
            joins more strangers; narrower misses people who turn as they come back.
        rivals: a track seen now, born after a ghost's exit but too old to be re-linked,
            inside the ghost's gate makes it wait (the person may have come back as that
            track). Off re-links more strangers.
        min_evidence: a track leaves a ghost only if the matcher's evidence for it and its
            phone (`PhoneMatcher.evidence`) is at least this when it is lost: a phone put
            on the wrong person leaves a ghost that re-links strangers.
        min_margin: the young track's evidence for the ghost's phone must lead its evidence
            for every other phone by this much (the matcher's log-likelihood-ratio units;
            its `hysteresis` is 1): the phone must already favour the returning track,
            however weakly, within the re-link window. Higher waits for more evidence (fewer
            re-links within the lag, fewer strangers).
        max_speed_diff_mps: the young track walks at the speed its ghost's person walked at
            before leaving, within this (m/s): people keep their own pace, strangers on the
            same path mostly do not. Wider admits more strangers; narrower loses returns
            whose first second's speed is noisy.
        min_track_s: seconds a young track must have been seen over (its first to its
            latest box) before its direction counts; before that it waits.
        sigma0_m: the ghost's position std at the exit, metres (the feet of a box at the image
            edge, the body's radius).
        speed_err_frac: the share of the walking speed the dead reckoning may be off by (the
            phone gives the direction of walking and the steps, not their length).
        max_blind_s: seconds a ghost may walk without a trusted bearing (a disk growing at the
            walking speed) and still re-link.
        min_speed_mps, max_speed_mps, default_speed_mps: the walking speed, from the track's
            seen ground positions of its last 2 s, is clipped to these; default where those
            give none.
        stand_energy_mps2: the vertical-bounce RMS (m/s^2) at or below which the phone's owner
            counts as standing (the ghost stops); as `PhoneBridgeInfiller.stand_energy_mps2`.
        gait_tau_s: time constant of the bounce energy's running mean, seconds.
    """

    max_age_s: float = bounded(30.0, 0.0, 3600.0)
    window_s: float = bounded(1.0, 0.0, 60.0)
    gate_sigmas: float = bounded(2.0, 0.0, 100.0)
    max_gate_m: float = bounded(4.0, 0.0, 100.0)
    range_sigmas: float = bounded(3.0, 0.0, 100.0)
    edge_margin_frac: float = bounded(0.5, 0.0, 100.0)
    max_turn_deg: float = bounded(45.0, 0.0, 180.0)
    rivals: bool = True
    min_evidence: float = bounded(20.0, -1e9, 1e9)
    min_margin: float = bounded(2.0, -1e9, 1e9)
    max_speed_diff_mps: float = bounded(0.3, 0.0, 100.0)
    min_track_s: float = bounded(0.5, 0.0, 60.0)
    sigma0_m: float = bounded(0.5, 0.0, 100.0)
    speed_err_frac: float = bounded(0.15, 0.0, 10.0)
    max_blind_s: float = bounded(1.0, 0.0, 3600.0)
    min_speed_mps: float = bounded(0.5, 0.0, 10.0)
    max_speed_mps: float = bounded(2.0, 0.0, 10.0)
    default_speed_mps: float = bounded(1.3, 0.0, 10.0)
    stand_energy_mps2: float = bounded(0.2, 0.0, 100.0)
    gait_tau_s: float = bounded(0.6, 0.0, 10.0)


@dataclass
class Ghost:
    """One hidden track's dead-reckoned ground position.

    Attributes:
        track_id: the hidden track's id. phone: its phone.
        t0: time of its last observed box, seconds. t: time of `pos`.
        pos: (2,) ground position (level frame: x right, z forward), metres.
        sigma: its std, metres. speed: the walking speed, m/s.
        blind_s: seconds walked without a trusted bearing.
        bearing: the phone's latest trusted bearing, degrees (NaN: none).
        evidence: the matcher's evidence for the track-phone pair when the track was lost
            (`PhoneMatcher.evidence`; NaN: not known).
    """

    track_id: int
    phone: str
    t0: float
    t: float
    pos: F64
    sigma: float
    speed: float
    blind_s: float = 0.0
    bearing: float = math.nan
    evidence: float = math.nan


class GhostRelinker:
    """Ghosts of hidden phone-holding tracks, and the young tracks they re-link (module doc).

    Args:
        camera: the camera (`trackfuse.geometry.CameraModel`, height known: feet through the
            ground plane; without a height the boxes' depths are used).
        image_size: (width, height) pixels; None: every box counts as at the edge.
        config: `RelinkConfig`.
    """

    def __init__(
        self,
        camera: object,
        image_size: tuple[float, float] | None = None,
        config: RelinkConfig | None = None,
    ) -> None:
        self.camera = camera
        self.image_size = image_size
        self.config = config if config is not None else RelinkConfig()
        self.ghosts: dict[int, Ghost] = {}
        self._energy: dict[str, float] = {}  # phone -> running mean of the bounce^2
        self._t: float | None = None
        #: every re-link: (time s, young id, old id, distance m, ghost sigma m, ghost age s,
        #: the matcher's evidence for the old track's phone when it was lost)
        self.events: list[tuple[float, int, int, float, float, float, float]] = []

    def ground(self, layouts: F64) -> F64:
        """(N, 2) ground positions (metres) of layouts (N, 5) [cx, cy, w, h, depth] px / m."""
        from trackfuse.heading import track_ground

        lay = np.asarray(layouts, np.float64).reshape(-1, 5)
        return track_ground(lay, self.camera) if len(lay) else np.zeros((0, 2))

    def at_edge(self, layouts: F64) -> NDArray[np.bool_]:
        """(N,) whether boxes (N, 5) lie within `edge_margin_frac` box widths of a border."""
        lay = np.asarray(layouts, np.float64).reshape(-1, 5)
        if self.image_size is None:
            return np.ones(len(lay), bool)
        w_img, h_img = (float(v) for v in self.image_size)
        m = self.config.edge_margin_frac * lay[:, 2]
        x1, x2 = lay[:, 0] - lay[:, 2] / 2, lay[:, 0] + lay[:, 2] / 2
        y1, y2 = lay[:, 1] - lay[:, 3] / 2, lay[:, 1] + lay[:, 3] / 2
        with np.errstate(invalid="ignore"):
            return (x1 <= m) | (x2 >= w_img - m) | (y1 <= m) | (y2 >= h_img - m)

    # -- per frame -------------------------------------------------------------------------
    def observe_phones(self, t: float, phone_ids: list[str], imu: F64) -> None:
        """Update each phone's gait energy from this frame's IMU19 rows (P, 19)."""
        from trackfuse.association.imu_features import vertical_acceleration

        dt = 0.1 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        if not len(phone_ids):
            return
        bounce = vertical_acceleration(np.asarray(imu, np.float64)[:, None, :])[:, 0] ** 2
        a = 1.0 - math.exp(-dt / max(self.config.gait_tau_s, 1e-9))
        for pid, b in zip(phone_ids, bounce.tolist()):
            if not math.isfinite(b):
                continue
            old = self._energy.get(pid)
            self._energy[pid] = b if old is None else old + a * (b - old)

    def walking(self, pid: str) -> float:
        """1 while the phone's bounce says its owner walks, 0 standing (1 when unknown)."""
        e = self._energy.get(pid)
        if e is None:
            return 1.0
        return float(math.sqrt(e) > self.config.stand_energy_mps2)

    def start(
        self,
        track_id: int,
        phone: str,
        t_last: float,
        seen: F64,
        seen_t: F64,
        evidence: float = math.nan,
    ) -> None:
        """A ghost for a track just hidden, from its seen layouts (M, 5) at times (M,) (the last
        is its last observed box, at `t_last`); replaces any ghost of that track. None when
        that box is not at the image's edge (`at_edge`) or has no ground position, or when
        the matcher's `evidence` for the pair is below `RelinkConfig.min_evidence`."""
        cfg = self.config
        seen = np.asarray(seen, np.float64).reshape(-1, 5)
        g = self.ground(seen)
        ok = np.isfinite(g).all(axis=1)
        weak = math.isfinite(evidence) and evidence < cfg.min_evidence
        if not len(seen) or not ok[-1] or weak or not self.at_edge(seen[-1:])[0]:
            self.ghosts.pop(track_id, None)
            return
        speed = cfg.default_speed_mps
        st = np.asarray(seen_t, np.float64)
        recent = ok & (st >= t_last - 2.0)
        if recent.sum() >= 2:
            i0 = int(np.flatnonzero(recent)[0])
            span = t_last - st[i0]
            if span >= 0.5:
                v = float(np.hypot(*(g[-1] - g[i0]))) / span
                speed = float(np.clip(v, cfg.min_speed_mps, cfg.max_speed_mps))
        self.ghosts[track_id] = Ghost(track_id, phone, t_last, t_last, g[-1].copy(),
                                      cfg.sigma0_m, speed, evidence=float(evidence))  # fmt: skip

    def advance(self, t: float, bearing_deg: dict[str, tuple[float, float]]) -> None:
        """Walk every ghost to time t along its phone's bearing (degrees clockwise from the
        optical axis, and its std; `HeadingCalibration.direction`), NaN: unknown (the ghost
        grows as a disk); ghosts older than `max_age_s` are dropped."""
        cfg = self.config
        for tid in list(self.ghosts):
            gh = self.ghosts[tid]
            if t - gh.t0 > cfg.max_age_s:
                del self.ghosts[tid]
                continue
            dt = t - gh.t
            if dt <= 0:
                continue
            walk = self.walking(gh.phone)
            b, sd = bearing_deg.get(gh.phone, (math.nan, math.nan))
            v = gh.speed * walk
            if math.isfinite(b):
                gh.bearing = b
                br = math.radians(b)
                gh.pos = gh.pos + v * dt * np.array([math.sin(br), math.cos(br)])
                lateral = math.sin(math.radians(min(sd if math.isfinite(sd) else 90.0, 90.0)))
                gh.sigma += v * dt * math.hypot(cfg.speed_err_frac, lateral)
            else:
                gh.sigma += v * dt
                gh.blind_s += dt * walk
            gh.t = t

    def end(self, track_ids: set[int] | list[int]) -> None:
        """Drop the ghosts of these tracks (seen again, or their phone is elsewhere)."""
        for tid in track_ids:
            self.ghosts.pop(int(tid), None)

    def match(
        self,
        young_ids: NDArray[np.int64],
        young_first_t: F64,
        young_layouts: F64,
        young_phones: list[str],
        candidates: set[int],
        young_born_at_edge: NDArray[np.bool_] | None = None,
        range_z: dict[str, F64] | None = None,
        young_heading_deg: F64 | None = None,
        others: tuple[NDArray[np.int64], F64, F64] | None = None,
        phone_margin: dict[str, F64] | None = None,
        young_speed_mps: F64 | None = None,
    ) -> dict[int, int]:
        """Which young tracks are ghosts coming back: {young id: ghost's track id}.

        Args:
            young_ids: (N,) tracks confirmed and not yet re-identified, observed this frame.
            young_first_t: (N,) their birth times, seconds.
            young_layouts: (N, 5) their layouts now.
            young_phones: (N,) the phone each holds ('' none): a young track holding another
                phone than the ghost's is not its person.
            candidates: the track ids the tracker can re-link to now (lost or removed).
            young_born_at_edge: (N,) whether each young track's first box was at the image's
                edge (`at_edge`); only those may take a ghost. None: all may.
            range_z: per ghost phone, (N,) how many stds its FTM range is from each young
                track's camera range (`PhoneMatcher.range_z`); a pair beyond
                `RelinkConfig.range_sigmas` is out (NaN, or a phone absent: no test).
            young_heading_deg: (N,) each young track's direction of walking since its birth
                (degrees, the bearing convention; NaN: too young or standing: it waits).
                None: no direction test.
            others: (ids (M,), birth times (M,), layouts (M, 5)) of every track observed now:
                one born after a ghost's exit, not among the young ones, and inside that
                ghost's gate makes the ghost ambiguous (it may be the person, come back
                earlier): it waits. None: no such test.
            phone_margin: per ghost phone, (N,) each young track's matcher evidence for that
                phone minus its best evidence for any other phone (`PhoneMatcher.evidence_of`);
                a pair below `RelinkConfig.min_margin` waits. None: no such test.
            young_speed_mps: (N,) each young track's ground speed since its birth (NaN:
                unknown, no test); a pair whose speed differs from the ghost's walking speed
                by more than `RelinkConfig.max_speed_diff_mps` is out. None: no such test.
        Returns:
            the pairs whose young track and ghost have no other candidate (a ghost with two
            young tracks in its gate, or a young track in two ghosts' gates, waits).
        """
        cfg = self.config
        ghosts = [g for g in self.ghosts.values()
                  if g.track_id in candidates and g.blind_s <= cfg.max_blind_s]  # fmt: skip
        n = len(young_ids)
        if not ghosts or n == 0:
            return {}
        pos = self.ground(young_layouts)  # (N, 2)
        gp = np.array([g.pos for g in ghosts])  # (G, 2)
        d = np.linalg.norm(pos[:, None, :] - gp[None], axis=-1)  # (N, G) metres
        sig = np.array([g.sigma for g in ghosts])
        gate = np.minimum(cfg.gate_sigmas * sig, cfg.max_gate_m)
        born_after = (
            np.asarray(young_first_t, np.float64)[:, None] > np.array([g.t0 for g in ghosts])[None]
        )
        phone_ok = np.array(
            [[not yp or yp == g.phone for g in ghosts] for yp in young_phones], bool
        ).reshape(n, len(ghosts))
        with np.errstate(invalid="ignore"):
            inside = (d <= gate[None]) & born_after & phone_ok & np.isfinite(d)
        if young_born_at_edge is not None:
            inside &= np.asarray(young_born_at_edge, bool)[:, None]
        if young_heading_deg is not None:
            from trackfuse.heading import wrap_deg

            gb = np.array([g.bearing for g in ghosts])
            yh = np.asarray(young_heading_deg, np.float64)
            with np.errstate(invalid="ignore"):
                turn = np.abs(wrap_deg(yh[:, None] - gb[None]))
                inside &= turn <= cfg.max_turn_deg  # NaN (unknown) is out: wait
        if range_z:
            for b, g in enumerate(ghosts):
                z = range_z.get(g.phone)
                if z is not None:
                    with np.errstate(invalid="ignore"):
                        inside[:, b] &= ~(np.asarray(z, np.float64) > cfg.range_sigmas)
        rival = np.zeros(len(ghosts), bool)
        if others is not None and len(others[0]):
            o_ids, o_t, o_lay = (np.asarray(a) for a in others)
            keep = ~np.isin(o_ids, np.asarray(young_ids))
            if keep.any():
                op = self.ground(o_lay[keep])
                od = np.linalg.norm(op[:, None, :] - gp[None], axis=-1)  # (M, G)
                after = o_t[keep][:, None] > np.array([g.t0 for g in ghosts])[None]
                with np.errstate(invalid="ignore"):
                    rival = ((od <= gate[None]) & after).any(axis=0)
        inside &= ~rival[None]
        if phone_margin is not None:
            for b, g in enumerate(ghosts):
                mg = phone_margin.get(g.phone)
                if mg is not None:
                    with np.errstate(invalid="ignore"):
                        inside[:, b] &= np.asarray(mg, np.float64) >= cfg.min_margin
        if young_speed_mps is not None:
            ys = np.asarray(young_speed_mps, np.float64)[:, None]
            gs = np.array([g.speed for g in ghosts])[None]
            with np.errstate(invalid="ignore"):
                inside &= ~(np.abs(ys - gs) > cfg.max_speed_diff_mps)
        # a pair is taken only where it is the one candidate of its young track and of its
        # ghost (any other is ambiguous: both wait for the next frame)
        sole = inside & (inside.sum(axis=1, keepdims=True) == 1) & (inside.sum(axis=0) == 1)
        out: dict[int, int] = {}
        for a, b in np.argwhere(sole).tolist():
            g = ghosts[b]
            out[int(young_ids[a])] = g.track_id
            self.events.append((g.t, int(young_ids[a]), g.track_id, round(float(d[a, b]), 3),
                                round(g.sigma, 3), round(g.t - g.t0, 3),
                                round(g.evidence, 3)))  # fmt: skip
        for old in out.values():
            self.ghosts.pop(old, None)
        return out
