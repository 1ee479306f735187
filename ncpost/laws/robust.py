"""`robust`: this project's own law. A small bank of Kalman filters learns the part's size and
the axis gain, each filter assuming a different speed of change and weighted by how well it
predicts; suspicious readings are re-measured before anything is learned from them; and the next
compensation is chosen knowing how well the gain is known.

Why this shape (docs/bench.md has the measured figures):

- The model is the replay's own, `measured = size + gain * com + noise`, with `size` (what the
  part would measure uncompensated) drifting as a random walk. Each filter's state is the size,
  a rate (zero but for one filter) and the gain, with their covariance. They enter the
  measurement linearly for a known `com`, so an ordinary (not extended) Kalman filter is exact.
- How fast the size drifts is not known and not the same on every machine or every hour (a
  steady process, a warm-up, a wheel that wears, a set-up quantised to 2 um). One filter's
  drift is a bet; the bank runs `filters` of them with drifts spread by the factor `spread`
  around `drift` (0.33, 1 and 3 um per part by default) and weights them by the likelihood of
  each reading, with `forget` letting the weights move when the process changes its pace.
  The size, gain and their covariance the control uses are the mixture's (moment matched).
- Steady wear is a rate, not a gain: a filter that assumes a slowly drifting size explains a
  compensation that has followed the wear for many parts by a lower gain (closed-loop
  identification bias: on `wheel_wear__queue=2` the bank believed 0.56 instead of 1 at the
  dressing, and overshot it by 6 um). One more filter, with the slowest drift, also carries
  a rate of change of the size (size += rate each part, the rate itself drifting by `trend`),
  so the wear has an explanation that leaves the gain alone (0.83 there) and the next part is
  aimed at size + rate. Learning the gain from consecutive differences instead was tried and
  is worse: a move is made because the last reading was high, so that reading's noise is in
  the difference and the gain comes out too big.
- Re-measure (the base's `_screen`): a reading further than `gate` standard deviations of the
  mixture's innovation from what the bank predicts is asked again before anything is learned.
  Chips or coolant on the part are gone on the second reading; a real change of the size
  stays, and is then learned as a jump (its variance is added to every filter's size), so a
  true step is corrected on the next program without waiting for the filters to creep up.
- The gain is learned from the law's own moves, in the profile's units (dimension per unit of
  compensation), weighted by how big the move was against the noise: the paper's PPD estimate
  (Eq. 14) with its mu = 0.5 mm^2 barely moves for moves of a few um, this one does.
- Cautious control: the compensation minimises the expected squared error of the next part
  given the uncertainty of the gain, u = (g (desired - size) - cov(size, gain)) / (g^2 + var(g)).
  While the gain is only known to +/- g_sd, a correction is about 1 / (1 + g_sd^2) of the
  certainty-equivalent one (0.55 for the default), which keeps the loop stable for a plant
  that moves anything from half to twice what the profile says; every move then tells the
  filters more about the gain, and the corrections grow to the full amount. The prior is wide
  (0.9) because a gain of 2, an axis that moves twice what the profile says (X in diameter
  taken for radius), must not be a surprise: with 0.6 it was 1.7 sigma away and the first move
  overshot by 47% (`--gain 2`: 31 bad parts against the causal bound's 24); with 0.9 by 10%.
  Chosen on the fresh draws (docs/bench.md), where 0.9 is the best of 0.6-1.2.
- Probing in quiet stretches. Where the process is quiet the only moves chase the scatter:
  each is made because the last reading was high or low, so it is correlated with the error
  of the size estimate it came from, and the reading after it looks like a bigger response
  than the move had (closed-loop identification bias; on `restart` the bank believed 1.93
  instead of 1 after 50 warm parts, so after the cold start it moved 7 um where 10 were
  needed). A move chosen before the reading is not correlated with that error. So when the
  program would move the part by less than `noise`, the law adds `probe` (0.5 um) to the part,
  down on one part and up on the next, times how unsure the gain still is (its sd over
  `g_sd`): the probe fades as the gain is learned. At 1 um scatter and a +/-5 um tolerance
  such an offset costs all but nothing. It cuts the bias, it does not remove it (the moves
  that chase the scatter are still made): 1.22 there; over quiet processes learned / true
  1.55 against 1.82 at gain 1, 2.28 against 2.82 at gain 0.5.
- Parts in the queue need no special care: the filters work on `measured - gain * applied`
  with the compensation each part was really ground with, and aim at the absolute size, so a
  part ground with an older program is never corrected twice (it only confirms the size).

- No dead band of its own (`dead_band` 0, used instead of the profile's `law.e_lim`): a band
  exists to keep a law from chasing the scatter, and the filters already weigh it (a reading
  moves the estimate by its Kalman gain, not by its error). Holding a 3 um error on purpose
  costs the part after it whenever the next jump adds 2 um; without the band `robust` has 29
  bad parts on the suite instead of 46 (not told the events; 30 against 42 with g_sd 0.6), and
  on the fresh draws (docs/bench.md) fewer too. `--param dead_band=0.003` is the profile's band
  again.

- Process events: after a dressing the size goes back to its fresh level (the mean size two
  parts after the earlier dressings and the start), the wear rate kept; after a wheel change or
  a restart the process is new, the bank is seeded again by the next reading, the learned gain
  kept, and the program goes back to the master's, as before the first part (nothing is known
  of the new process; the old one's compensation would only limit, through c_max, how far the
  part after the first new reading can be moved: on `restart` it cost the second cold part).
- Resets nobody told of. Not told the events, a dressing is a confirmed jump (still off after
  the re-measure) at least half-way back to the fresh level. Once the law has seen one, the
  process has shown that its wear is taken away without warning, and it aims `reset_lag`
  (1.5 um) behind the wear, times how sure the bank is of the wear's direction (about 1.2 um
  on the suite's wear). At 1 um scatter such an offset keeps a part inside a +/-5 um
  tolerance all but always, and every part ground with the worn-wheel program at the next
  unannounced dressing is that much closer
  (`wheel_wear__queue=2` not told: 4 bad parts instead of 6; fresh draws 2377 instead of 2418;
  at 2 um scatter it costs: 7254 against 7213). Told of any event, the plant announces its
  dressings and the law does not lag.

It keeps every machine guarantee of the base: c_max per part, com_limit, X resolution,
deterministic, and its state (nine floats per filter and one weight each) saves and restores
exactly.
"""

from __future__ import annotations

import math

from ncpost.laws.base import Law
from ncpost.laws.params import Param
from ncpost.laws.registry import register
from ncpost.process_events import EventKind

# one filter: [size, rate, gain] and the upper triangle of their covariance,
# [var(size), cov(size, rate), cov(size, gain), var(rate), cov(rate, gain), var(gain)]
Filter = list[float]
_IDX = ((3, 4, 5), (4, 6, 7), (5, 7, 8))  # where P[i][j] sits in a Filter
FRESH_PARTS = 2  # the size after this many parts from a dressing or start is its fresh level


def _prior(f: Filter, drift: float, trend: float) -> tuple[list[float], list[list[float]]]:
    """The filter's state and covariance for the next part: size += rate, plus the drifts."""
    x = [f[0] + f[1], f[1], f[2]]
    p = [[f[_IDX[i][j]] for j in range(3)] for i in range(3)]
    # P' = F P F' + Q with F = [[1, 1, 0], [0, 1, 0], [0, 0, 1]]
    row0 = [p[0][j] + p[1][j] for j in range(3)]
    p = [row0, list(p[1]), list(p[2])]
    for i in range(3):
        p[i][0] += p[i][1]
    p[0][0] += drift * drift
    p[1][1] += trend * trend
    return x, p


def _predict(f: Filter, drift: float, trend: float, noise: float, measured: float,
             applied: float) -> tuple[float, float]:
    """One filter's innovation and its variance."""
    x, p = _prior(f, drift, trend)
    h = (1.0, 0.0, applied)
    var = sum(h[i] * p[i][j] * h[j] for i in range(3) for j in range(3)) + noise * noise
    return measured - x[0] - applied * x[2], var


def _correct(f: Filter, drift: float, trend: float, noise: float, measured: float,
             applied: float, jumped: bool, bounds: tuple[float, float]) -> tuple[Filter, float]:
    """One filter's Kalman step; returns it and the log-likelihood of the reading."""
    x, p = _prior(f, drift, trend)
    nu, var = _predict(f, drift, trend, noise, measured, applied)
    if jumped:
        # still off after the re-measure: the size really jumped, so let it move there
        p[0][0] += nu * nu
        var += nu * nu
    ph = [p[i][0] + applied * p[i][2] for i in range(3)]  # P H'
    k = [v / var for v in ph]
    x = [x[i] + k[i] * nu for i in range(3)]
    x[2] = min(max(x[2], bounds[0]), bounds[1])
    p = [[p[i][j] - k[i] * ph[j] for j in range(3)] for i in range(3)]
    new = [*x, p[0][0], p[0][1], p[0][2], p[1][1], p[1][2], p[2][2]]
    return new, -0.5 * (nu * nu / var + math.log(var))


def _mixture(filters: list[Filter], weights: list[float]) -> tuple[float, float, float, float]:
    """Next part's size, gain, var(gain) and cov(size, gain) of the weighted bank."""
    pairs = list(zip(filters, weights, strict=True))
    nxt = [(f[0] + f[1], f[5] + f[7]) for f in filters]  # size + rate, its cov with the gain
    size = sum(w * n[0] for n, w in zip(nxt, weights, strict=True))
    gain = sum(w * f[2] for f, w in pairs)
    vg = sum(w * (f[8] + (f[2] - gain) ** 2) for f, w in pairs)
    c = sum(w * (n[1] + (n[0] - size) * (f[2] - gain))
            for (f, w), n in zip(pairs, nxt, strict=True))
    return size, gain, vg, c


@register
class Robust(Law):
    """A bank of Kalman filters on [size, gain], gated re-measure, cautious control."""

    name = "robust"
    PARAMS = {
        "noise": Param(0.001, "part scatter plus gauge noise, 1 sigma, mm", gt=0),
        "drift": Param(0.001, "middle filter's random change of the size per part, 1 sigma, mm",
                       ge=0),
        "spread": Param(3.0, "ratio of the drifts of neighbouring filters", ge=1),
        "filters": Param(3.0, "number of filters in the bank", ge=1, le=9, whole=True),
        "forget": Param(0.9, "how much of a filter's weight carries to the next part", gt=0,
                        le=1),
        "g": Param(1.0, "assumed plant gain: dimension per unit compensation", not_zero=True),
        "g_sd": Param(0.9, "how well that gain is known at the start, 1 sigma", ge=0),
        "gate": Param(3.0, "re-measure a reading this many sigmas off the prediction", gt=0),
        "trend": Param(0.00005, "one more filter, with the slowest drift, whose size also "
                       "follows a rate; the rate's change per part, 1 sigma, mm; 0: no such "
                       "filter", ge=0),
        "rate_sd": Param(0.0005, "how well that rate is known at the start, 1 sigma, mm per "
                         "part", ge=0),
        "dead_band": Param(0.0, "robust's own dead band: no change while |E| <= it, mm; "
                           "used instead of the profile's law.e_lim, never wider; 0: none",
                           ge=0),
        "reset_lag": Param(0.0015, "after an unannounced reset of the wear (a confirmed jump back "
                           "to the fresh level), aim this far behind the wear, mm; 0: never",
                           ge=0),
        "probe": Param(0.0005, "in a quiet stretch (the program would move the part less than "
                       "`noise`), move it this much up or down, part by part, times how "
                       "unsure the gain still is (its sd over g_sd), mm; 0: never", ge=0),
        "dress_sd": Param(0.002, "how well a dressing re-references the wheel: the size after "
                          "it, 1 sigma around the sizes after the earlier ones, mm", gt=0),
    }
    # bank: one Filter per drift (None before the first part); weights: their probabilities;
    # learn_from: parts numbered below it were ground before the last event and teach nothing
    # about the process after it; fresh: the mean size (uncompensated) of the first parts
    # after each dressing or start, and how many starts it averages; since: parts learned
    # since the last dressing or start; gain: the learned gain and its variance, kept across a
    # wheel change or restart (the axis has not changed)
    # resets: the unannounced resets seen (jumps back to the fresh level nobody told of);
    # told: whether any process event has been told (then dressings are announced)
    STATE = ("bank", "weights", "learn_from", "fresh", "fresh_count", "since", "gain", "resets",
             "told")

    def reset_state(self) -> None:
        self.bank: list[Filter] | None = None
        self.weights: list[float] = []
        self.learn_from: int | None = None
        self.fresh: float | None = None
        self.fresh_count = 0
        self.since = 0
        self.gain: list[float] | None = None
        self.resets = 0
        self.told = False

    def dead_band(self) -> float:
        """Its own, and never wider than the profile's: the filters already weigh the noise."""
        return min(self.params["dead_band"], self.settings.e_lim)

    def models(self) -> list[tuple[float, float]]:
        """Each filter's (drift, trend): `drift` times powers of `spread`, centred on the middle
        one, without a rate; then, if `trend` > 0, the slowest drift with a rate."""
        p = self.params
        n = int(p["filters"])
        bank = [(p["drift"] * p["spread"] ** (i - (n - 1) / 2), 0.0) for i in range(n)]
        return bank + [(bank[0][0], p["trend"])] if p["trend"] > 0 else bank

    def drifts(self) -> list[float]:
        return [d for d, _ in self.models()]

    def estimate(self) -> tuple[float, float, float, float] | None:
        """The bank's size, gain, var(gain), cov(size, gain); None before the first part."""
        return None if self.bank is None else _mixture(self.bank, self.weights)

    def _innovation(self, measured: float, applied: float) -> tuple[float, float]:
        """The bank's innovation and its variance (mixture of the filters' predictions)."""
        assert self.bank is not None
        mean = second = 0.0
        for f, (d, t), w in zip(self.bank, self.models(), self.weights, strict=True):
            nu, var = _predict(f, d, t, self.params["noise"], measured, applied)
            mean += w * nu
            second += w * (var + nu * nu)
        return mean, max(second - mean * mean, 0.0)

    def _before_event(self) -> bool:
        return (self.learn_from is not None and self.part_now is not None
                and self.part_now < self.learn_from)

    def _screen(self, measured: float, error: float, applied: float) -> str | None:
        if self.bank is None or self._before_event():
            return None
        nu, var = self._innovation(measured, applied)
        limit = self.params["gate"] * math.sqrt(var)
        if abs(nu) > limit:
            return (f"reading {measured:.6g} is {nu:+.4f} mm off the expected "
                    f"{measured - nu:.6g} (> {self.params['gate']:g} sigma = {limit:.4f})")
        return None

    def _learn(self, measured: float, applied: float
               ) -> tuple[list[Filter], list[float], bool]:
        """The bank after this reading, its weights, and whether the reading was a jump (still
        off after the re-measure)."""
        p = self.params
        if self.bank is None:
            g, var_g = self.gain or (p["g"], p["g_sd"] ** 2)
            models = self.models()
            bank = [[measured - g * applied, 0.0, g, p["noise"] ** 2, 0.0, 0.0,
                     (p["rate_sd"] if t else 0.0) ** 2, 0.0, var_g] for _, t in models]
            return bank, [1 / len(bank)] * len(bank), False
        jumped = self._screen(measured, 0.0, applied) is not None
        bounds = (min(p["g"] / 4, p["g"] * 4), max(p["g"] / 4, p["g"] * 4))
        bank, logs = [], []
        for f, (d, t), w in zip(self.bank, self.models(), self.weights, strict=True):
            new, loglik = _correct(f, d, t, p["noise"], measured, applied, jumped, bounds)
            bank.append(new)
            logs.append(p["forget"] * math.log(max(w, 1e-300)) + loglik)
        top = max(logs)
        raw = [math.exp(x - top) for x in logs]
        total = sum(raw)
        return bank, [x / total for x in raw], jumped

    def _aim(self, bank: list[Filter], weights: list[float], resets: int = 0
             ) -> tuple[float, str] | None:
        """The cautious compensation for the next part, or None if the numbers broke; behind
        the wear once `resets` unannounced resets have been seen."""
        size, gain, vg, c = _mixture(bank, weights)
        if resets and not self.told:
            size -= self._lag(bank, weights)
        u = (gain * (self.settings.desired - size) - c) / (gain * gain + vg)
        numbers = (u, size, gain, vg, c, *weights, *(x for f in bank for x in f))
        if not all(math.isfinite(v) for v in numbers):
            return None
        shares = "/".join(f"{w:.2f}" for w in weights)
        return u, (f"size {size:.6g} mm uncompensated, gain {gain:.3g} +/- {math.sqrt(vg):.2g}, "
                   f"drift weights {shares}")

    def _probed(self, aim: tuple[float, str], bank: list[Filter], weights: list[float]
                ) -> tuple[float, str]:
        """The aim plus a probe when the stretch is quiet: the part moved `probe` up on one
        part and down on the next, scaled by the gain's sd over its prior's. A move chosen in
        advance, not from the readings, is what teaches the gain without bias."""
        p = self.params
        _, gain, vg, _ = _mixture(bank, weights)
        if abs(aim[0] - self.current) * abs(gain) >= p["noise"]:
            return aim  # the law moves anyway: its moves teach the gain
        size = p["probe"] * min(1.0, math.sqrt(vg) / p["g_sd"]) if p["g_sd"] else 0.0
        if size == 0.0:
            return aim
        sign = 1.0 if self.parts_seen % 2 else -1.0
        return aim[0] + sign * size / abs(gain), f"{aim[1]}, probe {sign * size:+.2g} mm"

    def _a_reset(self, before: tuple[float, ...] | None, after: float) -> bool:
        """A jump at least half-way back to where the process started (its fresh level), not
        told of: a dressing nobody announced. Once events are told, dressings are too."""
        if self.told or before is None or self.fresh is None:
            return False
        return abs(after - self.fresh) < abs(before[0] - self.fresh) / 2

    def _lag(self, bank: list[Filter], weights: list[float]) -> float:
        """`reset_lag` in the direction of the wear, times how sure the bank is of that
        direction (P(rate > 0) - P(rate < 0) under its Gaussian)."""
        rate = sum(w * f[1] for f, w in zip(bank, weights, strict=True))
        var = sum(w * (f[6] + (f[1] - rate) ** 2) for f, w in zip(bank, weights, strict=True))
        sure = math.erf(rate / math.sqrt(2 * var)) if var > 0 else 0.0
        return self.params["reset_lag"] * sure

    def _propose(self, measured: float, error: float, applied: float) -> tuple[float, str]:
        if self._before_event():
            return self.current, f"ground before the event at part {self.learn_from}: not learned"
        before = self.estimate()
        bank, weights, jumped = self._learn(measured, applied)
        reset = jumped and self._a_reset(before, _mixture(bank, weights)[0])
        aim = self._aim(bank, weights, self.resets + reset)
        if aim is None:
            return float("nan"), "the filters cannot use this reading"
        aim = self._probed(aim, bank, weights)
        self.bank, self.weights = bank, weights
        if reset:
            self.resets += 1
            self.since = -1  # the fresh level is learned again, from the next two parts
        self.since += 1
        if self.since == FRESH_PARTS:
            level = sum(w * f[0] for f, w in zip(bank, weights, strict=True))
            self.fresh_count += 1
            self.fresh = level if self.fresh is None else (
                self.fresh + (level - self.fresh) / self.fresh_count)
        return aim[0], f"{aim[1]}, E={error:.6g}"

    def _on_event(self, kind: EventKind, part: int | None) -> tuple[float, str] | None:
        """After a dressing the size starts again near where it started after the earlier ones
        (the wear is gone, its rate stays) and is re-learned fast; after a wheel change or a
        restart the process is new but for the axis gain; a new batch may jump."""
        self.learn_from = part
        self.told = True
        if self.bank is None:
            return self.current, f"{kind} before any part: nothing learned yet"
        p = self.params
        if kind is EventKind.WHEEL_CHANGE or kind is EventKind.RESTART:
            _, gain, var_g, _ = _mixture(self.bank, self.weights)
            self.gain = [gain, var_g]
            self.bank, self.weights, self.fresh, self.fresh_count = None, [], None, 0
            self.since = 0
            # knowing nothing of the new process, as before the first part: the master program
            return 0.0, f"{kind}: a new process, the master program until the next part"
        jump = p["dress_sd"] ** 2
        bank = []
        for f in self.bank:
            if kind is EventKind.DRESS and self.fresh is not None:
                # size + rate is the next part's: back to the fresh level, the wear rate kept
                f = [self.fresh - f[1], f[1], f[2], jump, 0.0, 0.0, *f[6:]]
            else:
                f = [*f[:3], f[3] + jump, *f[4:]]
            bank.append(f)
        aim = self._aim(bank, self.weights)
        if aim is None:
            return self.current, f"{kind}: the filters cannot use it, holding"
        self.bank = bank
        if kind is EventKind.DRESS:
            self.since = 0
        return aim[0], f"{kind}: {aim[1]}"
