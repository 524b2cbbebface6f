"""Online semi-Markov decoding of a stream of per-frame class costs, with a fixed lag.

The stream is cut into background frames and action segments. A segment of action c over
frames j..i scores

    Σ_k w_k ((d_bg(k) − d_c(k)) / tau + rate_bias)  +  λ · ln p_c(duration)  +  bias

(w_k: the frame's duration in seconds, so a score does not depend on the frame rate; d: the
frame's nearest-neighbour cost per class; p_c: the action's log-normal duration model, zero
outside its allowed range); background frames score 0. The best cut of the frames so far is
found by dynamic programming over segment ends (F[i] = max(F[i−1], max_{c,j} F[j−1] + score)),
one step per frame, reading each segment's evidence from running sums.

A segment on the best cut becomes final once the stream is ``lag_s`` past its end; from then on
it is fixed (later frames are cut only after it), so an action is reported ``lag_s`` after its
decoded end plus at most one frame. At the end of the stream every segment of the best cut is
final. :func:`decode` runs the same decoder over a recorded cost sequence.
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge_app.spotting.interface import SpottedAction, SpottingError
from edge_app.spotting.stream_model import BACKGROUND, DecoderParams, verifier_feature_names

MAX_FRAME_S = 0.25  # a gap in the stream counts as at most this much evidence


@dataclass(frozen=True)
class _Seg:
    k: int  # action index
    j: int  # first frame (absolute index)
    i: int  # last frame (absolute index)


class _Rows:
    """Growable (n, width) float64 rows with an absolute index of the first kept row."""

    def __init__(self, width: int) -> None:
        self.a = np.zeros((64, width))
        self.n = 0
        self.base = 0

    def append(self, row: npt.ArrayLike) -> None:
        if self.n == self.a.shape[0]:
            self.a = np.concatenate([self.a, np.zeros_like(self.a)])
        self.a[self.n] = row
        self.n += 1

    def drop_before(self, absolute: int) -> None:
        d = absolute - self.base
        if d <= 0:
            return
        self.a[:self.n - d] = self.a[d:self.n]
        self.n -= d
        self.base = absolute

    def view(self) -> npt.NDArray[np.float64]:
        return self.a[:self.n]


class OnlineDecoder:
    """Per-frame costs in (``push``), final action segments out.

    classes: the cost columns' names (the actions and ``_background``); params: the decoder's
    settings (see :class:`DecoderParams`; its ``max_delay_s``: a segment the best cut takes up
    only later than this after its end — it was not on the best cut when its lag passed — is
    fixed but not reported); lag_s overrides params.lag_s. ``late``: how many segments were
    reported late, or left out for it; ``merged``: segments taken as the continuation of the
    same action reported just before (``params.refractory_s``); ``unsure``: final segments
    not reported for a confidence below ``params.min_confidence``; ``rejected``: final
    segments the ``params.verifier`` did not report. keep_features: keep each reported
    segment's verifier features (all of ``verifier_feature_names(actions)``, (F,)) in
    ``features``, in report order (for training the verifier; off in the service, where it
    would grow).
    """

    def __init__(self, classes: Sequence[str], params: DecoderParams,
                 lag_s: float | None = None, keep_features: bool = False) -> None:
        names = [str(c) for c in classes]
        if BACKGROUND not in names:
            raise SpottingError(f"decoder needs a {BACKGROUND!r} cost column; got {names}")
        self.actions = [c for c in names if c != BACKGROUND]
        missing = [c for c in self.actions if c not in params.durations]
        if missing or len(self.actions) < 2:
            raise SpottingError(f"decoder needs two or more actions, each with a duration "
                                f"model; missing durations for {missing}")
        self.params = params
        self.lag_ns = int((params.lag_s if lag_s is None else lag_s) * 1e9)
        if self.lag_ns < 0:
            raise SpottingError(f"lag_s={lag_s}: must be ≥ 0 (seconds after an action's end)")
        self.max_delay_ns = (None if params.max_delay_s is None
                             else max(int(params.max_delay_s * 1e9), self.lag_ns))
        self.late: collections.Counter[str] = collections.Counter()
        self.merged = 0
        self.unsure = 0
        self.rejected = 0
        self.features: list[npt.NDArray[np.float64]] | None = [] if keep_features else None
        self._prev: tuple[int, int] | None = None  # (action, end t_ns) of the last final one
        self._verify_idx: npt.NDArray[np.intp] | None = None
        if params.verifier is not None:
            known = verifier_feature_names(self.actions)
            unknown = [f for f in params.verifier.features if f not in known]
            if unknown:
                raise SpottingError(f"the model's verifier uses features {unknown} this "
                                    f"decoder does not compute (actions {self.actions}): "
                                    "rebuild the model with 'python tools/build_recogniser.py'")
            self._verify_idx = np.array([known.index(f) for f in params.verifier.features],
                                        np.intp)
        self._refractory_ns = int(params.refractory_s * 1e9)
        self._last: tuple[int, int] | None = None  # (action, end t_ns) of the last reported
        self._act = np.array([names.index(c) for c in self.actions], np.intp)
        self._bg = names.index(BACKGROUND)
        dur = [params.durations[c] for c in self.actions]
        self._mu = np.array([d.mu for d in dur])[:, None]
        self._sd = np.array([d.sd for d in dur])[:, None]
        self._lo = np.array([d.lo_s for d in dur])[:, None]
        self._hi = np.array([d.hi_s for d in dur])[:, None]
        self._hi_s = max(d.hi_s for d in dur)
        self._bias = np.full(len(self.actions), params.bias)
        na = len(self.actions)
        self._t = _Rows(3)  # t_ns, seq, w (s)
        self._cum = _Rows(na)  # running sum of evidence up to (not including) each frame
        # running sums of action costs, of valid counts, of (d_bg − d_c) / d_bg and of frames
        # each action won (lowest action cost, below the background's)
        self._cost = _Rows(4 * na)
        self._f = _Rows(1)  # F before each frame
        self._back: collections.deque[tuple[int, int] | None] = collections.deque()
        # per frame: the last frame up to it where the best cut ends a segment (−1: none), so
        # the cut is walked segment by segment, not frame by frame
        self._link: collections.deque[int] = collections.deque()
        self._sum_r = np.zeros(na)
        self._sum_c = np.zeros(4 * na)
        self._f_last = 0.0
        self._anchor = 0  # no segment may start before this frame (absolute)
        self._count = 0  # frames pushed
        self._last_t_ns: int | None = None

    # -- the dynamic programme ----------------------------------------------------------------
    def push(self, t_ns: int, seq: int, costs: npt.ArrayLike) -> list[SpottedAction]:
        """Add one frame's costs (C,) (NaN: no evidence at this frame); the segments that
        became final."""
        c = np.asarray(costs, np.float64)
        w = 0.0 if self._last_t_ns is None else min((t_ns - self._last_t_ns) / 1e9, MAX_FRAME_S)
        if self._last_t_ns is not None and t_ns <= self._last_t_ns:
            raise SpottingError(f"frame times must increase: {t_ns} after {self._last_t_ns}")
        self._last_t_ns = t_ns
        ca = c[self._act]
        ok = np.isfinite(ca) & np.isfinite(c[self._bg])
        r = np.where(ok, w * ((c[self._bg] - np.where(ok, ca, 0.0)) / self.params.tau
                              + self.params.rate_bias), 0.0)
        self._t.append((t_ns, seq, w))
        self._cum.append(self._sum_r)
        self._cost.append(self._sum_c)
        self._f.append((self._f_last,))
        self._sum_r = self._sum_r + r
        rel = np.where(ok, (c[self._bg] - np.where(ok, ca, 0.0))
                       / np.maximum(np.where(ok, c[self._bg], 1.0), 1e-9), 0.0)
        won = np.zeros(len(ca))
        if ok.any():
            k = int(np.argmin(np.where(ok, ca, np.inf)))
            won[k] = float(ca[k] < c[self._bg])
        self._sum_c = self._sum_c + np.concatenate([np.where(ok, ca, 0.0), ok, rel, won])
        self._count += 1
        f_after, back = self._best_end(self._t.n - 1, self._sum_r)
        self._f_last = f_after
        self._push_back(back)
        out = self._commit(t_ns, final=False)
        self._prune(t_ns)
        return out

    def finish(self) -> list[SpottedAction]:
        """At the end of the stream: every segment of the best cut is final."""
        if self._last_t_ns is None:
            return []
        return self._commit(self._last_t_ns, final=True)

    def _best_end(self, li: int, sum_after: npt.NDArray[np.float64]
                  ) -> tuple[float, tuple[int, int] | None]:
        """F after local frame li (the best cut of the frames up to it) and its back pointer:
        None (li is background) or (action, first frame of the segment ending at li)."""
        t = self._t.view()
        f = self._f.view()
        base = self._t.base
        t_i = t[li, 0]
        lo = max(self._anchor - base, 0,
                 int(np.searchsorted(t[:li + 1, 0], t_i - self._hi_s * 1e9, side="left")))
        best, arg = float(f[li, 0]), None
        if lo <= li:
            js = np.arange(lo, li + 1)
            dur_s = (t_i - t[js, 0]) / 1e9 + t[li, 2]
            ev = sum_after[:, None] - self._cum.view()[js].T  # (A, nJ): evidence of j..li
            lp = self._log_prior(dur_s)
            w = self.params.duration_weight  # 0: only the bounds (never 0 × −inf = nan)
            wlp = w * lp if w > 0 else np.where(np.isneginf(lp), -np.inf, 0.0)
            s = f[js, 0][None, :] + ev + wlp + self._bias[:, None]
            k, jj = np.unravel_index(int(np.argmax(s)), s.shape)
            if s[k, jj] > best:
                best, arg = float(s[k, jj]), (int(k), int(js[jj]) + base)
        return best, arg

    def _log_prior(self, dur_s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(A, n) duration log-prior of every action (``Duration.log_prob``, all at once)."""
        d = np.maximum(dur_s, 1e-6)[None, :]
        z = (np.log(d) - self._mu) / self._sd
        out: npt.NDArray[np.float64] = np.where((d >= self._lo) & (d <= self._hi), -0.5 * z * z,
                                                -np.inf)
        return out

    def _push_back(self, back: tuple[int, int] | None) -> None:
        i = self._t.base + len(self._back)  # the frame this back pointer is for
        self._back.append(back)
        self._link.append(i if back is not None else (self._link[-1] if self._link
                                                      else -1))

    def _path(self) -> list[_Seg]:
        """The best cut's segments after the anchor, in time order."""
        segs: list[_Seg] = []
        base = self._t.base
        lo = max(self._anchor, base)
        i = self._count - 1
        while i >= lo:
            e = self._link[i - base]
            if e < lo:
                break
            b = self._back[e - base]
            assert b is not None
            k, j = b
            j = max(j, lo)  # a segment that began before frames were forgotten
            segs.append(_Seg(k, j, e))
            i = j - 1
        return segs[::-1]

    def _commit(self, now_ns: int, final: bool) -> list[SpottedAction]:
        out: list[SpottedAction] = []
        while True:
            path = self._path()
            if not path:
                return out
            s = path[0]
            end_ns = int(self._t.view()[s.i - self._t.base, 0])
            if not final and now_ns - end_ns < self.lag_ns:
                return out
            # final later than its lag plus one frame: the best cut took it up late
            late = now_ns - end_ns > self.lag_ns + int(self._t.view()[-1, 2] * 1e9) + 1_000_000
            if late:
                self.late["left out" if self.max_delay_ns is not None and
                          now_ns - end_ns > self.max_delay_ns else "reported"] += 1
            start_ns = int(self._t.view()[s.j - self._t.base, 0])
            again = (self._last is not None and self._last[0] == s.k
                     and start_ns - self._last[1] < self._refractory_ns)
            if again:
                self.merged += 1
                self._last = (s.k, end_ns)
            elif not late or self.max_delay_ns is None or now_ns - end_ns <= self.max_delay_ns:
                a, x = self._action(s, now_ns)
                v = self.params.verifier
                if a.confidence < self.params.min_confidence:
                    self.unsure += 1
                elif (v is not None and self._verify_idx is not None
                      and v.probability(x[self._verify_idx]) < v.threshold):
                    self.rejected += 1
                else:
                    out.append(a)
                    if self.features is not None:
                        self.features.append(x)
                    self._last = (s.k, end_ns)
            self._prev = (s.k, end_ns)
            self._rebase(s.i + 1)

    def _rebase(self, anchor: int) -> None:
        """Fix the cut up to ``anchor`` (absolute): the frames after it are cut again with
        segments starting there or later, and the frames before it are forgotten."""
        self._anchor = anchor
        base = self._t.base
        la, n = anchor - base, self._t.n
        for _ in range(n - la):
            self._back.pop()
            self._link.pop()
        self._drop(anchor)
        la, n = anchor - self._t.base, self._t.n
        if la < n:
            f, cum = self._f.view(), self._cum.view()
            f_prev = float(f[la, 0])
            for li in range(la, n):
                f[li, 0] = f_prev
                f_prev, back = self._best_end(li, cum[li + 1] if li + 1 < n else self._sum_r)
                self._push_back(back)
            self._f_last = f_prev

    def _drop(self, absolute: int) -> None:
        d = min(absolute - self._t.base, len(self._back))
        for _ in range(max(0, d)):
            self._back.popleft()
            self._link.popleft()
        for rows in (self._t, self._cum, self._cost, self._f):
            rows.drop_before(min(absolute, rows.base + rows.n))

    def _prune(self, now_ns: int) -> None:
        """Forget frames no future segment can start at, unless the best cut still needs
        them (a segment not yet final)."""
        t = self._t.view()
        limit = now_ns - int((self._hi_s + self.lag_ns / 1e9 + 1.0) * 1e9)
        if t.shape[0] == 0 or t[0, 0] >= limit:
            return
        path = self._path()
        cut = int(np.searchsorted(t[:, 0], limit, side="left")) + self._t.base
        cut = min(cut, path[0].j if path else cut)
        if cut > self._t.base:
            self._anchor = max(self._anchor, cut)
            self._drop(cut)

    # -- reporting ------------------------------------------------------------------------------
    def _action(self, s: _Seg, now_ns: int
                ) -> tuple[SpottedAction, npt.NDArray[np.float64]]:
        """The final segment as reported, and its verifier features (F,)."""
        t = self._t.view()
        base = self._t.base
        label = self.actions[s.k]
        cs = self._cost.view()
        na = len(self.actions)
        end = cs[s.i + 1 - base] if s.i + 1 - base < self._cost.n else self._sum_c
        tot = end - cs[s.j - base]
        mean = tot[:na] / np.maximum(tot[na:2 * na], 1)
        conf = 0.0
        if tot[na:2 * na].max() > 0 and int(np.argmin(mean)) == s.k:
            second = float(np.partition(mean, 1)[1])
            conf = float(np.clip((second - mean[s.k]) / max(second, 1e-12), 0.0, 1.0))
        t0, t1 = int(t[s.j - base, 0]), int(t[s.i - base, 0])
        s0, s1 = int(t[s.j - base, 1]), int(t[s.i - base, 1])
        x = self._verifier_features(s.k, conf, tot, t0, t1)
        return SpottedAction(label, t0, t1, conf, s0, s1, t_emit_ns=now_ns), x

    def _verifier_features(self, k: int, conf: float, tot: npt.NDArray[np.float64],
                           t0_ns: int, t1_ns: int) -> npt.NDArray[np.float64]:
        """Every verifier feature of a segment of action k from t0_ns to t1_ns (its first and
        last frame), in ``verifier_feature_names`` order: its confidence; the mean of
        (d_bg − d_c) / d_bg over its valid frames; its duration's z-score under k's model and
        the z-score's magnitude; ln of its duration (s, ≥ 1 ms); the share of its valid frames
        k won; ln(0.1 + the gap in s from the last final segment's end, at most 30); whether
        that segment was also k; one indicator per action."""
        na = len(self.actions)
        n_ok = tot[na + k]
        rel = float(tot[2 * na + k] / n_ok) if n_ok > 0 else 0.0
        won = float(tot[3 * na + k] / n_ok) if n_ok > 0 else 0.0
        d = max((t1_ns - t0_ns) / 1e9, 1e-3)
        z = float((np.log(d) - self._mu[k, 0]) / self._sd[k, 0])
        gap = 30.0 if self._prev is None else min(max((t0_ns - self._prev[1]) / 1e9, 0.0), 30.0)
        same = float(self._prev is not None and self._prev[0] == k)
        onehot = np.zeros(na)
        onehot[k] = 1.0
        return np.concatenate([[conf, rel, z, abs(z), np.log(d), won, np.log(0.1 + gap), same],
                               onehot])


def decode(times_ns: Sequence[int] | npt.NDArray[np.int64],
           seqs: Sequence[int] | npt.NDArray[np.int64], costs: npt.ArrayLike,
           classes: Sequence[str], params: DecoderParams, lag_s: float | None = None,
           features: list[npt.NDArray[np.float64]] | None = None) -> list[SpottedAction]:
    """The online decoder run over a whole recorded stream: costs (T, C) per frame.
    features: if given, each reported action's verifier features (F,) are appended to it."""
    dec = OnlineDecoder(classes, params, lag_s, keep_features=features is not None)
    c = np.asarray(costs)
    out: list[SpottedAction] = []
    for t, q, row in zip(times_ns, seqs, c, strict=True):
        out += dec.push(int(t), int(q), row)
    out += dec.finish()
    if features is not None and dec.features is not None:
        features.extend(dec.features)
    return out
