"""Bump and slip detection: wheel odometry checked against the accelerometer.

With the accelerometer as the velocity input (:func:`robotd.fusion.model.propagate`) the
filter predicts the body velocity from what the body felt; wheel odometry is then a
*measurement* of that velocity, and its innovation says whether the wheels still tell
the truth. They stop telling it when the robot is blocked or shoved by another robot
(the wheels keep turning, the body does something else), and while the tyres spin up
after such a contact. Real robots detect this the same way: a bump shows as an
acceleration the drive cannot make, slip as wheels that disagree with the inertial
velocity.

:class:`SlipMonitor` holds the small state machine (snapshotted with the filter, so a
replay decides exactly as the first pass did):

- a *hit* — an accelerometer sample over ``bump_accel_m_s2``, harder than the drive can
  push — starts a slip episode at once, and the accelerometer carries the velocity from
  that sample on; a *bump* — a sample at the rail of the range, a collision whose
  velocity change the sensor could not measure — does too, and the filter also widens
  the velocity covariance by ``bump_dv_m_s`` per axis (robotd.fusion.resets);
- :meth:`SlipMonitor.odometry` can also start one after ``slip_start_samples`` odometry
  samples in a row beyond ``slip_chi2``, but the filter only consults it *during* an
  episode: outside one the wheels are the velocity input, so their innovation cannot
  show slip (a skid without a hit goes undetected);
- a *skid* — the wheels changing speed without the body, found by the traction check
  (robotd.fusion.traction) — starts one too, back-dated to the start of its window;
- during the episode odometry is not used; it ends when ``slip_end_samples`` samples in
  a row agree with the filter's velocity within ``slip_agree_m_s`` plus twice their own
  noise, when a second of vision fixes drifts from the filter's track as the wheels say
  (robotd.fusion.vouch: the velocity the episode carried was wrong, the wheels are right),
  or after ``slip_max_s`` (the filter's velocity may have drifted by then); in the last
  two cases the velocity is widened so the wheels take over again. A kidnap
  re-initialisation moves the position only: the episode and its velocity go on.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

UPDATE, SKIP, RESUME = "update", "skip", "resume"


@dataclass(frozen=True)
class SlipParams:
    """Thresholds (see the module docstring); from ``[fusion]``."""

    chi2: float
    start_samples: int
    agree_m_s: float
    end_samples: int
    max_s: float
    bump_dv_m_s: float


@dataclass(frozen=True, slots=True)
class SlipState:
    """The slip monitor's state, part of the filter's snapshots."""

    active: bool = False  # in a slip episode
    since_ns: int = 0  # the episode's start
    bad: int = 0  # odometry samples over the gate in a row (not slipping yet)
    agree: int = 0  # agreeing odometry samples in a row (slipping)


class SlipMonitor:
    """The slip state machine; :meth:`state` / :meth:`restore` for the filter's snapshots.

    The state is one immutable :class:`SlipState`, replaced when it changes (rarely
    outside an episode), so a snapshot costs nothing.
    """

    def __init__(self, params: SlipParams) -> None:
        self.params = params
        self._state = SlipState()
        self.timed_out = False  # the last odometry() ended the episode by its timeout

    @property
    def active(self) -> bool:
        """True during a slip episode."""
        return self._state.active

    @property
    def since_ns(self) -> int:
        """Start of the current (or last) episode."""
        return self._state.since_ns

    def state(self) -> SlipState:
        """The state (for snapshots)."""
        return self._state

    def restore(self, state: SlipState) -> None:
        """Back to a :meth:`state`."""
        self._state = state

    def bump(self, t_ns: int) -> bool:
        """A hit or bump (accelerometer) at ``t_ns``; True when it starts an episode."""
        s = self._state
        started = not s.active
        self._state = replace(s, active=True, since_ns=t_ns if started else s.since_ns, agree=0)
        return started

    def start(self, t_ns: int) -> bool:
        """A skid found by the traction check at ``t_ns``; True when it starts an episode."""
        started = not self._state.active
        if started:
            self._state = replace(self._state, active=True, since_ns=t_ns, agree=0)
        return started

    def end(self, t_ns: int) -> None:
        """End the episode now (the filter re-initialised its position and velocity)."""
        if self._state.active:
            self._state = replace(self._state, active=False, bad=0, agree=0)

    def odometry(self, t_ns: int, d2: float, miss_m_s: float, noise_m_s: float) -> str:
        """Decide about one odometry sample at ``t_ns``.

        ``d2``: its translation innovation's Mahalanobis distance²; ``miss_m_s``: the
        innovation's length (m/s); ``noise_m_s``: the sample's own velocity noise (m/s).
        Returns ``"update"`` (use it), ``"skip"`` (slipping: do not), or ``"resume"``
        (the episode ended with this sample: use it, after widening the velocity if the
        episode timed out — the caller checks :attr:`timed_out`).
        """
        p, s = self.params, self._state
        self.timed_out = False
        if not s.active:
            if d2 <= p.chi2:
                if s.bad:
                    self._state = replace(s, bad=0)
                return UPDATE
            if s.bad + 1 >= p.start_samples:
                self._state = SlipState(active=True, since_ns=t_ns, bad=0, agree=0)
            else:
                self._state = replace(s, bad=s.bad + 1)
            return SKIP
        agree = s.agree + 1 if miss_m_s <= p.agree_m_s + 2.0 * noise_m_s else 0
        if agree >= p.end_samples or (t_ns - s.since_ns) / 1e9 >= p.max_s:
            self.timed_out = agree < p.end_samples
            self._state = replace(s, active=False, bad=0, agree=0)
            return RESUME
        if agree != s.agree:
            self._state = replace(s, agree=agree)
        return SKIP
