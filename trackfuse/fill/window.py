"""`SpanWindowInfiller`: a fixed-length filler (a learned model's window) on tracks of any length.

Each hidden span is cut out with context around it, all cut windows go to the inner filler in
one batched call, and spans the window cannot hold go to a fallback filler.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from trackfuse.fill.base import InfillBatch, Infiller, InfillResult

__all__ = ["SpanWindowInfiller"]

F64 = NDArray[np.float64]


class SpanWindowInfiller(Infiller):
    """Fit a fixed-length filler to hidden spans of tracks of any length.

    Each hidden span of each (B, T) window is cut out with up to `length` frames around it
    (context split evenly before and after, more on one side when the other runs out), all cut
    windows go to `inner` in one call, and the filled frames are written back. Spans longer
    than `length - 2` frames (no room for an observation on both sides) and windows `inner`
    leaves NaN go to `fallback` (None: left NaN).

    Args:
        inner: the fixed-length filler (e.g. `PredictorInfiller`, length = its model's T).
        length: its window length, frames.
        fallback: the filler for what `inner` cannot fill.
        max_span: the longest span, frames, that goes to `inner` (default and at most
            `length - 2`); longer ones go to `fallback`. Lower leaves more to the fallback.
        base_from_fallback: when `inner` has `fill_with_base` (a PDR-base
            `PredictorInfiller`), the fallback fills the whole rows first and each cut
            window gets its part of that fill as the base (which then also serves the
            frames left to the fallback, so it runs once).
    """

    def __init__(
        self,
        inner: Infiller,
        length: int,
        fallback: Infiller | None = None,
        max_span: int | None = None,
        base_from_fallback: bool = True,
    ) -> None:
        if length < 3:
            raise ValueError(f"SpanWindowInfiller.length must be >= 3, got {length}")
        self.inner, self.length, self.fallback = inner, int(length), fallback
        self.max_span = self.length - 2 if max_span is None else min(int(max_span), self.length - 2)
        self.base_from_fallback = bool(base_from_fallback)
        self.name = getattr(inner, "name", "infiller")

    def fill(self, batch: InfillBatch) -> InfillResult:
        b, t = batch.shape
        seen = batch.mask & batch.valid
        out = np.where(seen[..., None], batch.layouts, np.nan)
        spread = np.where(seen[..., None], 0.0, np.full((b, t, 5), np.nan))
        # the fallback's fill of the whole rows, first, where the inner filler takes a base
        # (`fill_with_base`: a PDR-base checkpoint refines the dead reckoning of the whole
        # track instead of redoing it from the few seen frames of its window)
        fb = None
        if (
            self.fallback is not None
            and self.base_from_fallback
            and hasattr(self.inner, "fill_with_base")
        ):
            fb = self.fallback.fill(batch)

        def inner(sub: InfillBatch, base: np.ndarray | None) -> InfillResult:
            if base is None:
                return self.inner.fill(sub)
            return self.inner.fill_with_base(sub, base)  # type: ignore[attr-defined]

        if t <= self.length and self.max_span >= self.length - 2:
            res = inner(batch, None if fb is None else np.asarray(fb.layouts, np.float64))
            out, spread = self._merge(res, batch, out, spread, slice(None))
            return self._fallback(batch, out, self._base_spread(batch, out, spread, fb), fb)
        cuts: list[tuple[int, int, int, int, int]] = []  # (row, lo, hi, span_lo, span_hi)
        for i in range(b):
            v = np.flatnonzero(batch.valid[i])
            if len(v) == 0:
                continue
            n = v[-1] + 1
            hid = ~seen[i, :n]
            edges = np.flatnonzero(np.diff(np.r_[0, hid.astype(np.int8), 0]))
            for s0, s1 in zip(edges[::2], edges[1::2]):
                span = s1 - s0
                if span > self.max_span:
                    continue
                room = self.length - span
                before = min(room // 2, s0)
                after = min(room - before, n - s1)
                before = min(room - after, s0)
                cuts.append((i, s0 - before, s1 + after, s0, s1))
        if cuts:
            tl = self.length
            base = None if fb is None else np.full((len(cuts), tl, 5), np.nan)
            rows = []
            for j, (i, lo, hi, _, _) in enumerate(cuts):
                if base is not None:
                    base[j, : hi - lo] = fb.layouts[i, lo:hi]  # type: ignore[union-attr]
                ph = None if batch.phone is None else batch.phone[i, lo:hi]
                rows.append((batch.layouts[i, lo:hi], seen[i, lo:hi], batch.times[i, lo:hi], ph))
            n_ph = None if batch.phone is None else batch.phone.shape[2]
            sub = InfillBatch.pack(rows, batch.image_size, length=tl, phone_channels=n_ph)
            res = inner(sub, base)
            r_lay = np.asarray(res.layouts, np.float64)
            r_sp = None if res.spread is None else np.asarray(res.spread, np.float64)
            for j, (i, lo, _, s0, s1) in enumerate(cuts):
                out[i, s0:s1] = r_lay[j, s0 - lo : s1 - lo]
                if r_sp is not None:
                    spread[i, s0:s1] = r_sp[j, s0 - lo : s1 - lo]
        return self._fallback(batch, out, self._base_spread(batch, out, spread, fb), fb)

    @staticmethod
    def _base_spread(batch: InfillBatch, out: F64, spread: F64, fb: InfillResult | None) -> F64:
        """Spread of the frames a base-taking inner filler filled: sqrt(samples' spread² +
        base spread²), the base's alone where the inner gave none (one sample). The model
        refines the dead reckoning and is about as accurate as it, so the base's uncertainty
        still applies; the samples' own spread is far narrower than their error, and alone
        it would make the tracker trust predicted boxes far too much. PDR's own spread errs
        wide on purpose (`trackfuse.fill.pdr`) (measured: docs/results.md)."""
        if fb is None or fb.spread is None:
            return spread
        fbs = np.asarray(fb.spread, np.float64)
        filled = batch.valid & ~batch.mask & np.isfinite(out[..., :4]).all(axis=2)
        use = filled[..., None] & np.isfinite(fbs)
        comb = np.sqrt(np.where(np.isfinite(spread), spread, 0.0) ** 2 + fbs**2)
        return np.where(use, comb, spread)

    @staticmethod
    def _merge(
        res: InfillResult, batch: InfillBatch, out: F64, spread: F64, sel: slice
    ) -> tuple[F64, F64]:
        lay = np.asarray(res.layouts, np.float64)
        hidden = (~batch.mask & batch.valid)[..., None]
        out = np.where(hidden, lay, out)
        if res.spread is not None:
            spread = np.where(hidden, np.asarray(res.spread, np.float64), spread)
        return out, spread

    def _fallback(
        self, batch: InfillBatch, out: F64, spread: F64, res: InfillResult | None = None
    ) -> InfillResult:
        todo = batch.valid & ~batch.mask & ~np.isfinite(out[..., :4]).all(axis=2)
        if self.fallback is not None and todo.any():
            res = res if res is not None else self.fallback.fill(batch)
            fb = np.asarray(res.layouts, np.float64)
            out = np.where(todo[..., None], fb, out)
            if res.spread is not None:
                spread = np.where(todo[..., None], np.asarray(res.spread, np.float64), spread)
        return InfillResult(out, spread)
