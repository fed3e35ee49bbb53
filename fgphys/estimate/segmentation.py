"""A long recording cut into what the physics can smooth and what it cannot: a ball in
free flight, a ball on the floor (low hops, rolling, at rest) and a ball in a hand, which
throws, catches and carries it with forces no model of ours knows. The recording is cut at
the tracking gaps no free fall bridges. Each observed time's acceleration is fitted, with
its standard error, by a quadratic over the observed times around it (isolated wild points
left out, the rest reweighted robustly); a time is in flight where that acceleration is
within half of gravity's magnitude of free fall (3 standard errors given), on the floor
where the ball's centre is within its band of the contact height, and held otherwise: a
hand that holds the ball still is a full g from free fall. Short runs are noise (a soft
ball rings for a few frames after its release; a window over a bounce is neither flight nor
floor) and join their neighbours; each flight's ends next to a hold are then placed where
the hand lets go or takes the ball."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgphys.estimate.noise import MAD_TO_SIGMA

WINDOW_TIMES = 15  # the fewest observed times in each acceleration fit
HELD_SHARE_OF_G = 0.5  # how far from free fall (in |g|) a held ball's acceleration is at least
FLOOR_BAND_RADII = 0.25  # the floor's band: a real ball deforms, a real floor is uneven
KINDS = ("flight", "floor", "held")
MIN_RUN_TIMES = 5  # the fewest observed times a segment has
GAP_STEPS = 3.0  # a tracking gap: more than this many median steps between observed times


@dataclass(frozen=True)
class Segment:
    kind: str  # one of KINDS
    first: int  # first and last index into the recording's distinct times
    last: int


@dataclass(frozen=True)
class Floor:
    up: np.ndarray  # unit vector against gravity
    contact_height_m: float  # the ball's centre at rest on the floor, along `up`
    band_m: float  # the centre within this of the contact height is on the floor

    def above(self, p_world: np.ndarray) -> np.ndarray:
        """How far each position's centre is above its contact height (m)."""
        return p_world @ self.up - self.contact_height_m

    def near(self, p_world: np.ndarray) -> np.ndarray:
        """Which positions are within the floor's band (NaN ones are not)."""
        return np.abs(self.above(p_world)) <= self.band_m


def find_segments(t_s: np.ndarray, p_world: np.ndarray, gravity: np.ndarray,
                  floor: Floor | None, sigma_m: float) -> tuple[Segment, ...]:
    """The recording's segments, in time order, covering every distinct time; `p_world`
    holds one position per time (NaN where none was observed), `sigma_m` is the
    observations' noise (m). The recording is first cut at each tracking gap that no free
    fall bridges (`_pieces`); each piece is labelled on its own."""
    seen = np.flatnonzero(~np.isnan(p_world[:, 0]))
    if len(seen) < WINDOW_TIMES:
        return (Segment("held", 0, len(t_s) - 1),)
    g = np.asarray(gravity, dtype=float)
    t_seen, p_seen = t_s[seen], p_world[seen]
    window = window_times(t_seen, sigma_m, HELD_SHARE_OF_G * np.linalg.norm(g))
    runs = []
    for lo, hi in _pieces(t_seen, p_seen, g, sigma_m, window):
        runs += [(kind, a + lo, b + lo) for kind, a, b in
                 _labelled(t_seen[lo:hi], p_seen[lo:hi], g, floor, sigma_m, window)]
    # each run reaches to the observed time before the next: unobserved times go with
    # the run they follow
    starts = [0] + [int(seen[first]) for _, first, _ in runs[1:]]
    stops = starts[1:] + [len(t_s)]
    return tuple(Segment(KINDS[kind], start, stop - 1)
                 for (kind, _, _), start, stop in zip(runs, starts, stops))


def _labelled(t_s, p_world, g, floor: Floor | None, sigma_m: float, window: int):
    """(kind, first, last) runs of one piece: all held where it is shorter than a window."""
    if len(t_s) < window:
        return [(2, 0, len(t_s) - 1)]
    wild = gross_outliers(t_s, p_world, sigma_m)
    a_world, sd_a, p_fit = window_fits(t_s, p_world, sigma_m, window, wild)
    off = np.linalg.norm(a_world - g, axis=1) - 3.0 * sd_a
    labels = np.where(off <= HELD_SHARE_OF_G * np.linalg.norm(g), 0, 2)
    if floor is not None:
        # on the floor where the observation is (an impact's few frames, which a window
        # smooths away) or the window's fitted position is (one outlier is no hop off it)
        labels[(labels == 2) & (floor.near(p_world) | floor.near(p_fit))] = 1
    runs = _cleaned(_runs(labels), window)
    return _without_crumbs(_released_and_caught(runs, t_s, p_world, g, sigma_m, window, wild))


def _pieces(t_s, p_world, g, sigma_m: float, w: int) -> list[tuple[int, int]]:
    """[lo, hi) index ranges split at the gaps (more than GAP_STEPS median steps) that no
    free fall bridges: one fitted with gravity alone to the `w` observed times on each side
    misses the median one by more than 3.4 sigma per axis. A ball lost in flight stays one
    piece; one lost in a hand, or rolling out of view, is cut there, so that a window can
    never tie a hand's motion on one side to a flight on the other."""
    step = float(np.median(np.diff(t_s)))
    cuts = [0]
    for i in np.flatnonzero(np.diff(t_s) > GAP_STEPS * step):
        first, last = max(cuts[-1], i - w + 1), min(len(t_s) - 1, i + w)
        fit = _free_fall(t_s, p_world, g, first, last)
        miss = [_miss(fit, t_s[k], p_world[k], g) for k in range(first, last + 1)]
        if np.median(miss) > 3.4 * sigma_m:
            cuts.append(int(i) + 1)
    return list(zip(cuts, cuts[1:] + [len(t_s)]))


def window_times(t_s: np.ndarray, sigma_m: float, tolerance: float) -> int:
    """The odd number of observed times (at least WINDOW_TIMES, at most a quarter of them)
    whose quadratic fit, at the median step and `sigma_m` of noise, gives the acceleration
    with a standard error of a sixth of `tolerance` (m/s^2): so that 3 of them leave half
    the tolerance to tell a hand from free fall. For uniform steps dt the error is
    2 sigma sqrt(180 / (w (w^2 - 1) (w^2 - 4))) / dt^2, about 27 sigma / (w^2.5 dt^2)."""
    dt = float(np.median(np.diff(t_s)))
    need = (2.0 * np.sqrt(180.0) * sigma_m / (dt ** 2 * tolerance / 6.0)) ** 0.4
    w = int(np.clip(np.ceil(need), WINDOW_TIMES, max(WINDOW_TIMES, len(t_s) // 4)))
    return w + 1 - w % 2


def window_fits(t_s: np.ndarray, p_world: np.ndarray, sigma_m: float, w: int = WINDOW_TIMES,
                wild: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, dim) accelerations, (n,) their standard errors and (n, dim) positions: a
    quadratic in time fitted to the `w` observed times around each, without the gross
    outliers (`wild`, else `gross_outliers`), by least squares reweighted with Huber's
    weights; the standard error from the fit's robust residual scale."""
    index = _window_starts(t_s, w)[:, None] + np.arange(w)[None, :]
    dt = t_s[index] - t_s[:, None]
    design = np.stack([np.ones_like(dt), dt, 0.5 * dt ** 2], axis=2)  # (n, w, 3)
    y = p_world[index]  # (n, w, dim)
    if wild is None:
        wild = gross_outliers(t_s, p_world, sigma_m)
    keep = (~wild)[index].astype(float)
    weight = keep
    for _ in range(3):  # Huber's weights at 3 robust sigmas: an outlier the screen missed
        normal = np.einsum("nwi,nw,nwj->nij", design, weight, design)
        inverse = np.linalg.pinv(normal)  # pinv: a window may have lost a few points
        coef = inverse @ np.einsum("nwi,nw,nwd->nid", design, weight, y)
        residual = y - design @ coef
        # the residuals' scale robustly (their median absolute value), so that one outlier
        # does not take the test's power over a whole window
        kept = np.where(keep[:, :, None] > 0, np.abs(residual), np.nan).reshape(len(t_s), -1)
        dof = np.maximum(keep.sum(axis=1) - 3.0, 1.0) / np.maximum(keep.sum(axis=1), 1.0)
        s2 = (MAD_TO_SIGMA * np.nanmedian(kept, axis=1)) ** 2 / dof
        limit = 3.0 * np.sqrt(s2 * y.shape[2])[:, None]
        norm = np.linalg.norm(residual, axis=2)
        weight = keep * np.minimum(1.0, limit / np.maximum(norm, 1e-300))
    return coef[:, 2, :], np.sqrt(np.maximum(inverse[:, 2, 2] * s2, 0.0)), coef[:, 0, :]


def gross_outliers(t_s: np.ndarray, p_world: np.ndarray, sigma_m: float) -> np.ndarray:
    """Where an observation is more than 10 sigma from the quadratic through its two
    neighbours on each side (the four nearest on one side at the ends), and further than
    they are from theirs: an isolated wild point, not a hand's push (smooth, so its
    neighbours predict it)."""
    n = len(t_s)
    miss = np.zeros(n)
    if n < 5:
        return np.zeros(n, dtype=bool)
    for k in range(n):
        lo = min(max(k - 2, 0), n - 5)
        near = np.array([i for i in range(lo, lo + 5) if i != k])
        dt = t_s[near] - t_s[k]
        design = np.column_stack([np.ones(4), dt, dt ** 2])
        coef = np.linalg.lstsq(design, p_world[near], rcond=None)[0]
        miss[k] = np.linalg.norm(p_world[k] - coef[0])
    wild = miss > 10.0 * sigma_m
    local_max = np.array([miss[k] >= miss[max(0, k - 2):k + 3].max() for k in range(n)])
    return wild & local_max


def _window_starts(t_s: np.ndarray, w: int) -> np.ndarray:
    """Each time's window: centred, unless a window on one side of it spans less than half
    the time (a gap in the tracking: the times across it may belong to other motion)."""
    n = len(t_s)
    span = t_s[w - 1:] - t_s[:n - w + 1]  # of the window starting at each index
    centred = np.clip(np.arange(n) - w // 2, 0, n - w)
    lo = np.clip(np.arange(n) - w + 1, 0, n - w)
    starts = centred.copy()
    for k in np.flatnonzero(span[centred] > 2.0 * np.min(span)):
        options = np.arange(lo[k], min(k, n - w) + 1)
        # of the compact ones, the most nearly centred
        compact = options[span[options] <= 1.01 * np.min(span[options])]
        best = compact[np.argmin(np.abs(compact - centred[k]))]
        if span[centred[k]] > 2.0 * span[best]:
            starts[k] = best
    return starts


def _weighted_fit(design, y, keep):
    normal = np.einsum("nwi,nw,nwj->nij", design, keep, design)
    rhs = np.einsum("nwi,nw,nwd->nid", design, keep, y)
    coef = np.linalg.pinv(normal) @ rhs  # pinv: a window may have lost all but a few
    return coef, y - design @ coef


def _released_and_caught(runs, t_s, p_world, g, sigma_m: float, w: int, wild: np.ndarray):
    """Each flight's ends next to a hold moved to where the hand lets go (or takes it): a
    window's acceleration lags a release (the hand's push at the window's edge still pulls
    the fit), so the labels start a flight a few times late and end it a few early.

    Where the noise lets a single time show a push at the tolerance within 3 steps
    (1/2 tolerance (3 dt)^2 over 3.4 sigma), the flight's own first (last) `w` times,
    fitted with gravity alone, are extrapolated back (on) one time after another while each
    falls within 3.4 sigma per axis of it (chi-square 3, 0.99). With more noise that walk
    runs on into the hand, and the change point is taken instead: of the splits within a
    window of the labels' boundary, the one where free fall on the flight's side and a
    quadratic (any constant acceleration: the hand) on the other leave the least squares.
    (On raw motion capture the change point is worse: a soft ball rings for some frames
    after its release, which a quadratic fits better than free fall.)"""
    runs = [list(run) for run in runs]
    keep = ~wild
    step = float(np.median(np.diff(t_s)))
    tolerance = HELD_SHARE_OF_G * np.linalg.norm(g)
    walk = 0.5 * tolerance * (3.0 * step) ** 2 > 3.4 * sigma_m
    for k, (label, first, last) in enumerate(runs):
        if label != 0:
            continue
        if k > 0 and runs[k - 1][0] == 2:
            lo = runs[k - 1][1] + 3
            if walk:
                b = _walked(t_s, p_world, g, sigma_m, first, min(last, first + w - 1), lo, -1)
            else:
                options = range(max(lo, first - w), min(last - 2, first + w // 2) + 1)
                b = min(options, key=lambda b: _split_cost(t_s, p_world, keep, g, b, w, True),
                        default=first)
            runs[k - 1][2], runs[k][1] = b - 1, b
        if k + 1 < len(runs) and runs[k + 1][0] == 2:
            hi = runs[k + 1][2] - 3
            if walk:
                e = _walked(t_s, p_world, g, sigma_m, max(runs[k][1], last - w + 1), last, hi, 1)
            else:
                options = range(max(runs[k][1] + 2, last - w // 2), min(hi, last + w) + 1)
                e = min(options, key=lambda e: _split_cost(t_s, p_world, keep, g, e + 1, w,
                                                           False), default=last)
            runs[k][2], runs[k + 1][1] = e, e + 1
    return [tuple(run) for run in runs]


def _walked(t_s, p_world, g, sigma_m: float, first: int, last: int, bound: int,
            direction: int) -> int:
    """The flight's end (first time if direction is -1, last if 1) after the walk."""
    fit = _free_fall(t_s, p_world, g, first, last)
    end = first if direction < 0 else last
    while (end + direction - bound) * direction <= 0 and \
            _miss(fit, t_s[end + direction], p_world[end + direction], g) <= 3.4 * sigma_m:
        end += direction
    return end


def _split_cost(t_s, p_world, keep, g, b: int, w: int, flight_after: bool) -> float:
    """Least squares of free fall on one side of the split before time index b and of a
    quadratic on the other, each over at most `w` times."""
    before = np.arange(max(0, b - w), b)
    after = np.arange(b, min(len(t_s), b + w))
    free, hand = (after, before) if flight_after else (before, after)
    return _rss(t_s, p_world, free[keep[free]], g) + _rss(t_s, p_world, hand[keep[hand]], None)


def _rss(t_s, p_world, index, g) -> float:
    """Least squares of free fall under `g` through the times `index`, or of a quadratic
    (any constant acceleration) where `g` is None."""
    dt = t_s[index] - t_s[index[0]]
    y = p_world[index] if g is None else p_world[index] - 0.5 * np.outer(dt ** 2, g)
    design = np.column_stack([np.ones_like(dt), dt] + ([dt ** 2] if g is None else []))
    residual = y - design @ np.linalg.lstsq(design, y, rcond=None)[0]
    return float(np.sum(residual ** 2))


def _free_fall(t_s, p_world, g, first: int, last: int):
    """(t0, p0, v0): position and velocity at t0 of the free fall through times first..last."""
    t0 = t_s[first]
    dt = t_s[first:last + 1] - t0
    y = p_world[first:last + 1] - 0.5 * np.outer(dt ** 2, g)
    design = np.column_stack([np.ones_like(dt), dt])
    coef = np.linalg.lstsq(design, y, rcond=None)[0]
    return t0, coef[0], coef[1]


def _miss(fit, t: float, p: np.ndarray, g) -> float:
    """The largest per-axis distance of `p` (at `t`) from the free fall `fit`."""
    t0, p0, v0 = fit
    dt = t - t0
    return float(np.max(np.abs(p - (p0 + v0 * dt + 0.5 * g * dt ** 2))))


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """(label, first, last) of each run of equal labels."""
    edges = np.flatnonzero(np.diff(labels)) + 1
    firsts = np.concatenate([[0], edges])
    lasts = np.concatenate([edges - 1, [len(labels) - 1]])
    return [(int(labels[a]), int(a), int(b)) for a, b in zip(firsts, lasts)]


def _cleaned(runs, shortest: int) -> list[tuple[int, int, int]]:
    """Runs shorter than `shortest` joined to their neighbours: first the short holds,
    then the rest, shortest first. A run between two of one kind takes that kind (a soft
    ball rings for a few frames after its release: short holds inside a flight); one
    between flight and the floor (a window over a bounce) is flight, the bounce models' own
    business. A short flight or floor run left over, too short for the physics, is held; a
    short hold left over stays (a catch at the end of a track)."""
    runs = list(runs)
    for group in ((2,), (0, 1)):
        while True:
            short = [k for k, (label, first, last) in enumerate(runs)
                     if label in group and last - first + 1 < shortest]
            merge = [k for k in sorted(short, key=lambda k: runs[k][2] - runs[k][1])
                     if _sandwich(runs, k) is not None]
            if not merge:
                break
            k = merge[0]
            runs[k] = (_sandwich(runs, k),) + runs[k][1:]
            runs = _merged(runs)
    # a flight that is not a hop between two contacts must be long enough to tell from a
    # hand moving the ball at nearly free fall
    return _merged([(2 if b - a + 1 < (2 * shortest if label == 0 else shortest) else label,
                     a, b) for label, a, b in runs])


def _without_crumbs(runs) -> list[tuple[int, int, int]]:
    """A run of fewer than MIN_RUN_TIMES is no segment any model can be solved on (one
    outlier among three times, or a window's noise): it joins its longer neighbour."""
    runs = list(runs)
    while len(runs) > 1:
        lengths = [b - a + 1 for _, a, b in runs]
        k = int(np.argmin(lengths))
        if lengths[k] >= MIN_RUN_TIMES:
            break
        nearest = k - 1 if k == len(runs) - 1 or (k > 0 and lengths[k - 1] >= lengths[k + 1]) \
            else k + 1
        runs[k] = (runs[nearest][0],) + runs[k][1:]
        runs = _merged(runs)
    return runs


def _sandwich(runs, k: int) -> int | None:
    """The kind a run takes from its neighbours, if they agree (flight and the floor agree
    on flight), else None."""
    if k == 0 or k == len(runs) - 1:
        return None
    before, after = runs[k - 1][0], runs[k + 1][0]
    return before if before == after else 0 if {before, after} == {0, 1} else None


def _merged(runs):
    out = [runs[0]]
    for kind, a, b in runs[1:]:
        if kind == out[-1][0]:
            out[-1] = (kind, out[-1][1], b)
        else:
            out.append((kind, a, b))
    return out
