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

from dataclasses import dataclass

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


class SlipMonitor:
    """The slip state machine; :meth:`state` / :meth:`restore` for the filter's snapshots."""

    def __init__(self, params: SlipParams) -> None:
        self.params = params
        self.active = False
        self.since_ns = 0
        self.bad = 0  # odometry samples over the gate in a row (not slipping yet)
        self.agree = 0  # agreeing samples in a row (slipping)

    def state(self) -> tuple[bool, int, int, int]:
        """The state as a tuple (for snapshots)."""
        return (self.active, self.since_ns, self.bad, self.agree)

    def restore(self, state: tuple[bool, int, int, int]) -> None:
        """Back to a :meth:`state` tuple."""
        self.active, self.since_ns, self.bad, self.agree = state

    def bump(self, t_ns: int) -> bool:
        """A hit or bump (accelerometer) at ``t_ns``; True when it starts an episode."""
        started = not self.active
        if started:
            self.active, self.since_ns = True, t_ns
        self.agree = 0
        return started

    def start(self, t_ns: int) -> bool:
        """A skid found by the traction check at ``t_ns``; True when it starts an episode."""
        started = not self.active
        if started:
            self.active, self.since_ns, self.agree = True, t_ns, 0
        return started

    def end(self, t_ns: int) -> None:
        """End the episode now (the filter re-initialised its position and velocity)."""
        if self.active:
            self.active, self.agree, self.bad = False, 0, 0

    def odometry(self, t_ns: int, d2: float, miss_m_s: float, noise_m_s: float) -> str:
        """Decide about one odometry sample at ``t_ns``.

        ``d2``: its translation innovation's Mahalanobis distance²; ``miss_m_s``: the
        innovation's length (m/s); ``noise_m_s``: the sample's own velocity noise (m/s).
        Returns ``"update"`` (use it), ``"skip"`` (slipping: do not), or ``"resume"``
        (the episode ended with this sample: use it, after widening the velocity if the
        episode timed out — the caller checks :attr:`timed_out`).
        """
        p = self.params
        self.timed_out = False
        if not self.active:
            if d2 <= p.chi2:
                self.bad = 0
                return UPDATE
            self.bad += 1
            if self.bad >= p.start_samples:
                self.active, self.since_ns, self.agree, self.bad = True, t_ns, 0, 0
            return SKIP
        if miss_m_s <= p.agree_m_s + 2.0 * noise_m_s:
            self.agree += 1
        else:
            self.agree = 0
        if self.agree >= p.end_samples or (t_ns - self.since_ns) / 1e9 >= p.max_s:
            self.timed_out = self.agree < p.end_samples
            self.active, self.agree, self.bad = False, 0, 0
            return RESUME
        return SKIP

    timed_out = False
