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
from dataclasses import dataclass, field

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


@dataclass(frozen=True)
class Final:
    """A segment the best cut fixed, before the reporting rules: the action as it would be
    reported (``t_emit_ns``: when it became final), its action index, its verifier features
    (F,), and the stream's last frame length (ns) at that time (for lateness)."""

    action: SpottedAction
    k: int
    features: npt.NDArray[np.float64] = field(repr=False)
    frame_ns: int


class Gate:
    """The reporting rules over final segments, in order: one final later than its lag plus
    a frame is late (counted in ``late``; left out past ``max_delay_ns``); one of the action
    last reported that starts within ``refractory_s`` of its end is its continuation
    (``merged``); then ``min_confidence`` (``unsure``) and the verifier (``rejected``). Which
    segments become final does not depend on these rules, so one decoding can be judged by
    many of them (the tuner's cache)."""

    def __init__(self, actions: Sequence[str], params: DecoderParams, lag_ns: int) -> None:
        self.params = params
        self.lag_ns = lag_ns
        self.max_delay_ns = (None if params.max_delay_s is None
                             else max(int(params.max_delay_s * 1e9), lag_ns))
        self._refractory_ns = int(params.refractory_s * 1e9)
        self.late: collections.Counter[str] = collections.Counter()
        self.merged = self.unsure = self.rejected = 0
        self._last: tuple[int, int] | None = None  # (action, end t_ns) of the last reported
        self._verify_idx: npt.NDArray[np.intp] | None = None
        if params.verifier is not None:
            known = verifier_feature_names(list(actions))
            unknown = [f for f in params.verifier.features if f not in known]
            if unknown:
                raise SpottingError(f"the model's verifier uses features {unknown} this "
                                    f"decoder does not compute (actions {list(actions)}): "
                                    "rebuild the model with 'edge-app train'")
            self._verify_idx = np.array([known.index(f) for f in params.verifier.features],
                                        np.intp)

    def admit(self, f: Final) -> bool:
        """Whether the final segment is reported (the counters and the last report updated)."""
        a = f.action
        since_end = a.t_emit_ns - a.t_end_ns
        late = since_end > self.lag_ns + f.frame_ns + 1_000_000
        left_out = late and self.max_delay_ns is not None and since_end > self.max_delay_ns
        if late:
            self.late["left out" if left_out else "reported"] += 1
        if (self._last is not None and self._last[0] == f.k
                and a.t_start_ns - self._last[1] < self._refractory_ns):
            self.merged += 1
            self._last = (f.k, a.t_end_ns)
            return False
        if left_out:
            return False
        v = self.params.verifier
        if a.confidence < self.params.min_confidence:
            self.unsure += 1
        elif (v is not None and self._verify_idx is not None
              and v.probability(f.features[self._verify_idx]) < v.threshold):
            self.rejected += 1
        else:
            self._last = (f.k, a.t_end_ns)
            return True
        return False


class OnlineDecoder:
    """Per-frame costs in (``push``), final action segments out.

    classes: the cost columns' names (the actions and ``_background``); params: the decoder's
    settings (see :class:`DecoderParams`; its ``max_delay_s``: a segment the best cut takes up
    only later than this after its end — it was not on the best cut when its lag passed — is
    fixed but not reported); lag_s overrides params.lag_s. The reporting rules and their
    counters (``late``, ``merged``, ``unsure``, ``rejected``) are the :class:`Gate`'s.
    keep_finals: keep every final segment (:class:`Final`, reported or not) in ``finals``
    (for training and tuning; off in the service, where it would grow).
    """

    def __init__(self, classes: Sequence[str], params: DecoderParams,
                 lag_s: float | None = None, keep_finals: bool = False) -> None:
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
        self.gate = Gate(self.actions, params, self.lag_ns)
        self.finals: list[Final] | None = [] if keep_finals else None
        self._prev: tuple[int, int] | None = None  # (action, end t_ns) of the last final one
        self._act = np.array([names.index(c) for c in self.actions], np.intp)
        self._bg = names.index(BACKGROUND)
        dur = [params.durations[c] for c in self.actions]
        self._mu = np.array([d.mu for d in dur])[:, None]
        self._sd = np.array([d.sd for d in dur])[:, None]
        self._lo = np.array([d.lo_s for d in dur])[:, None]
        self._hi = np.array([d.hi_s for d in dur])[:, None]
        self._hi_s = max(d.hi_s for d in dur)
        self._bias = np.full(len(self.actions), params.bias)
        self._prior: dict[bytes, npt.NDArray[np.float64]] = {}  # weighted log-prior by dur_s
        self._init_state(len(self.actions))

    def _init_state(self, na: int) -> None:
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

    @property
    def late(self) -> collections.Counter[str]:
        return self.gate.late

    @property
    def merged(self) -> int:
        return self.gate.merged

    @property
    def unsure(self) -> int:
        return self.gate.unsure

    @property
    def rejected(self) -> int:
        return self.gate.rejected

    # -- the dynamic programme ----------------------------------------------------------------
    def evidence(self, w_s: npt.NDArray[np.float64], costs: npt.NDArray[np.float64]
                 ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Per frame, from frame lengths w_s (T,) s and costs (T, C): the evidence of each
        action (T, A) and the running-sum increments (T, 4A) (costs, valid, relative margin,
        won); NaN costs give none."""
        ca = costs[:, self._act]
        bg = costs[:, self._bg:self._bg + 1]
        ok = np.isfinite(ca) & np.isfinite(bg)
        margin = bg - np.where(ok, ca, 0.0)
        r = np.where(ok, w_s[:, None] * (margin / self.params.tau + self.params.rate_bias), 0.0)
        rel = np.where(ok, margin / np.maximum(np.where(ok, bg, 1.0), 1e-9), 0.0)
        lowest = np.where(ok, ca, np.inf)
        k = np.argmin(lowest, axis=1)
        won = np.zeros_like(ca)
        rows = np.flatnonzero(ok.any(axis=1))
        won[rows, k[rows]] = (ca[rows, k[rows]] < bg[rows, 0]).astype(np.float64)
        return r, np.concatenate([np.where(ok, ca, 0.0), ok, rel, won], axis=1)

    def push(self, t_ns: int, seq: int, costs: npt.ArrayLike) -> list[SpottedAction]:
        """Add one frame's costs (C,) (NaN: no evidence at this frame); the segments that
        became final."""
        if self._last_t_ns is not None and t_ns <= self._last_t_ns:
            raise SpottingError(f"frame times must increase: {t_ns} after {self._last_t_ns}")
        w = 0.0 if self._last_t_ns is None else min((t_ns - self._last_t_ns) / 1e9, MAX_FRAME_S)
        r, inc = self.evidence(np.array([w]), np.asarray(costs, np.float64)[None, :])
        return self.step(t_ns, seq, w, r[0], inc[0])

    def step(self, t_ns: int, seq: int, w_s: float, r: npt.NDArray[np.float64],
             inc: npt.NDArray[np.float64]) -> list[SpottedAction]:
        """Add one frame whose evidence (A,) and increments (4A,) are already computed
        (:meth:`evidence`; ``w_s``: its length in s); the segments that became final."""
        self._last_t_ns = t_ns
        self._t.append((t_ns, seq, w_s))
        self._cum.append(self._sum_r)
        self._cost.append(self._sum_c)
        self._f.append((self._f_last,))
        self._sum_r = self._sum_r + r
        self._sum_c = self._sum_c + inc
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
            dur_s = (t_i - t[lo:li + 1, 0]) / 1e9 + t[li, 2]
            s = sum_after - self._cum.view()[lo:li + 1]  # (nJ, A): evidence of j..li
            s += f[lo:li + 1]
            s += self._weighted_prior(dur_s)
            s += self._bias
            st = s.T  # action-major, as the ties are broken: the first action, then start
            k, jj = np.unravel_index(int(np.argmax(st)), st.shape)
            if st[k, jj] > best:
                best, arg = float(st[k, jj]), (int(k), lo + int(jj) + base)
        return best, arg

    def _weighted_prior(self, dur_s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(n, A) λ × duration log-prior of segments of ``dur_s`` (n,) seconds (λ = 0: only the
        bounds, never 0 × −inf = nan); cached by the durations, which repeat frame after frame
        in a stream at a steady rate."""
        key = dur_s.tobytes()
        hit = self._prior.get(key)
        if hit is None:
            lp = self._log_prior(dur_s)
            w = self.params.duration_weight
            hit = np.ascontiguousarray((w * lp if w > 0 else
                                        np.where(np.isneginf(lp), -np.inf, 0.0)).T)
            if len(self._prior) >= 512:
                self._prior.clear()
            self._prior[key] = hit
        return hit

    def _log_prior(self, dur_s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(A, n) unnormalised duration log-prior of every action: −½ z² of its log-normal
        :class:`Duration`, −inf outside [lo_s, hi_s]."""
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
            a, x = self._action(s, now_ns)
            f = Final(a, s.k, x, int(self._t.view()[-1, 2] * 1e9))
            if self.finals is not None:
                self.finals.append(f)
            if self.gate.admit(f):
                out.append(a)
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


def decode_finals(times_ns: Sequence[int] | npt.NDArray[np.int64],
                  seqs: Sequence[int] | npt.NDArray[np.int64], costs: npt.ArrayLike,
                  classes: Sequence[str], params: DecoderParams, lag_s: float | None = None
                  ) -> tuple[list[SpottedAction], list[Final]]:
    """The online decoder run over a whole recorded stream, costs (T, C) per frame (each
    frame's evidence computed at once, then the frames pushed one by one, as live): the
    reported actions and every final segment (:class:`Final`)."""
    dec = OnlineDecoder(classes, params, lag_s, keep_finals=True)
    t = np.asarray(times_ns, np.int64)
    q = np.asarray(seqs, np.int64)
    c = np.asarray(costs, np.float64)
    if t.shape[0] != q.shape[0] or c.shape[:1] != t.shape or c.ndim != 2:
        raise SpottingError(f"times {t.shape}, frame numbers {q.shape} and costs {c.shape} of "
                            "one stream must have one row per frame")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise SpottingError(f"frame times must increase: {t[k + 1]} after {t[k]}")
    w = np.minimum(np.diff(t, prepend=t[:1]) / 1e9, MAX_FRAME_S)
    r, inc = dec.evidence(w, c)
    out: list[SpottedAction] = []
    for i in range(t.size):
        out += dec.step(int(t[i]), int(q[i]), float(w[i]), r[i], inc[i])
    out += dec.finish()
    assert dec.finals is not None
    return out, dec.finals


def judge(finals: Sequence[Final], classes: Sequence[str], params: DecoderParams,
          lag_s: float | None = None) -> list[Final]:
    """The final segments ``params``' reporting rules report (:class:`Gate`): the decoding of
    settings that differ from the decoded ones only in ``refractory_s``, ``min_confidence``,
    ``max_delay_s`` or the verifier, without decoding again."""
    gate = Gate([c for c in classes if c != BACKGROUND], params,
                int((params.lag_s if lag_s is None else lag_s) * 1e9))
    return [f for f in finals if gate.admit(f)]


def decode(times_ns: Sequence[int] | npt.NDArray[np.int64],
           seqs: Sequence[int] | npt.NDArray[np.int64], costs: npt.ArrayLike,
           classes: Sequence[str], params: DecoderParams, lag_s: float | None = None,
           features: list[npt.NDArray[np.float64]] | None = None) -> list[SpottedAction]:
    """The online decoder run over a whole recorded stream: costs (T, C) per frame.
    features: if given, each reported action's verifier features (F,) are appended to it."""
    out, finals = decode_finals(times_ns, seqs, costs, classes, params, lag_s)
    if features is not None:
        reported = {id(a) for a in out}
        features.extend(f.features for f in finals if id(f.action) in reported)
    return out
