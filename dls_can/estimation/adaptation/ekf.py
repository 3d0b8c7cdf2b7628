"""The recursive mass / grade / converter-factor estimator: an extended Kalman filter.

State x = [M, kappa, s, b, e]: vehicle mass [kg], the converter factor kappa on the torque
model's turbine torque, s = sin(theta) of the road grade, the bias b [m/s^2] of a longitudinal
accelerometer (if one is mapped), and e, the torque model's relative error at the operating
point now. Two measurements (docs/adaptation.md):

* the drive equation, eq. 12 with the carrier-side shaft torque, as a pseudo-measurement of 0::

      h1(x) = kappa u (1 + e) - d - M (a + c s) = 0      (+ brake torque while braking)

  u = T_t / (R_i R_d) the model's turbine torque at the wheel, d = I_cr,i w_cr' / R_d +
  I_wheels w_w' + r_t C_a V|V| the known inertia and drag torques, a = r_t (r_t w_w' + g mu_r),
  c = g r_t. It is bilinear in (M, s) (and in (kappa, e)): hence an EKF;
* the accelerometer's kinematic grade, which senses ``g s + b``.

**Why e.** A torque model's error is not white: it is a function of the operating point (engine
speed, speed ratio, oil), so over a launch or a tip-in it is one offset, not a fresh draw every
100 ms. Taken as white (the drive equation's noise alone) ten updates a second would each count
as an independent 5 % measurement, and one launch would tell the mass to 1 %: the filter
believed it, and one event moved the mass by what its error, not its information, said. Here
the relative error is a first-order Gauss-Markov process, std ``torque_error`` and correlation
time ``torque_correlation`` (the time over which the operating point moves on): within an
event the mass is separated from it only as far as the regressors differ, so one event teaches
about what one independent torque measurement does, and events apart in time add up. kappa is
the error's persistent part (months), e its operating-point part (seconds).

Why an EKF and not RLS with two forgetting factors (Vahidi et al. 2005): the accelerometer is a
second measurement of s alone, which an RLS on [M, M sin(theta)] cannot take linearly; the
process noise is physical (the grade changes with distance travelled, the mass hardly at all), so
nothing is forgotten while the car stands or cruises (forgetting RLS winds its covariance up in an
unexcited cruise); and the slow parameters are gated by zeroing their gain rows (a Schmidt, or
"consider", update with the Joseph form, exact for any gain) when the drive gives no information
about them. Which of M and kappa is learned is only which of them has a prior variance: a state
with zero variance and no cross-covariance never moves.

Plain Python floats (5 x 5): the update runs at 10 Hz on the tick path.
"""

from __future__ import annotations

import math

GRAVITY = 9.80665
#: A drive-equation innovation beyond this many of its predicted std updates the grade only (a
#: Schmidt update for M and kappa): the model says it is not noise, and what the random walk of
#: the grade does not foresee is a grade that changed under a brake or over a gap in the drive
#: information, or a brake not detected; while coasting with ``hold_on_load`` it updates
#: nothing (a brake coming on). 3 std: a gaussian innovation exceeds it 0.3 % of the time. A
#: drift that stays within it sample by sample is the learning event's test to catch
#: (:mod:`~dls_can.estimation.adaptation.event`).
SLOW_GATE = 3.0
#: The number of states.
N = 5

Vector = list[float]
Matrix = list[list[float]]


class AdaptationFilter:
    """EKF on x = [M, kappa, s, b, e]; ``predict`` then ``update_drive`` /
    ``update_accelerometer``."""

    __slots__ = ("x", "P", "_q_mass", "_q_kappa", "_q_grade", "_c", "slow_learned",
                 "_e_var", "_e_time")

    def __init__(self, *, mass: float, mass_std: float, kappa: float, kappa_std: float,
                 learn_mass: bool, mass_drift: float, kappa_drift: float, grade_change: float,
                 accelerometer_bias_std: float, tire_radius: float, torque_error: float = 0.0,
                 torque_correlation: float = 1.0) -> None:
        """Prior: M or kappa learned (the other held: zero variance), grade 0 +- 10 %, the
        torque error 0 +- ``torque_error`` (0: none modelled), correlated over
        ``torque_correlation`` seconds."""
        self.slow_learned = 0 if learn_mass else 1
        self.x: Vector = [mass, kappa, 0.0, 0.0, 0.0]
        var_m = mass_std**2 if learn_mass else 0.0
        var_k = 0.0 if learn_mass else kappa_std**2
        self._e_var = torque_error**2
        self._e_time = torque_correlation
        diagonal = (var_m, var_k, 0.1**2, accelerometer_bias_std**2, self._e_var)
        self.P: Matrix = [[diagonal[i] if i == j else 0.0 for j in range(N)] for i in range(N)]
        self._q_mass = mass_drift**2 if learn_mass else 0.0
        self._q_kappa = 0.0 if learn_mass else kappa_drift**2
        self._q_grade = grade_change**2
        self._c = GRAVITY * tire_radius

    def copy(self) -> AdaptationFilter:
        """An independent copy (state and covariance)."""
        # built through __init__ (a compiled class cannot be made with object.__new__ and has
        # no __slots__ to loop over), then every attribute overwritten
        twin = AdaptationFilter(mass=1.0, mass_std=0.0, kappa=1.0, kappa_std=0.0,
                                learn_mass=True, mass_drift=0.0, kappa_drift=0.0,
                                grade_change=0.0, accelerometer_bias_std=0.0, tire_radius=1.0)
        twin.x = list(self.x)
        twin.P = [list(row) for row in self.P]
        twin._q_mass, twin._q_kappa, twin._q_grade = self._q_mass, self._q_kappa, self._q_grade
        twin._c, twin.slow_learned = self._c, self.slow_learned
        twin._e_var, twin._e_time = self._e_var, self._e_time
        return twin

    def take(self, other: AdaptationFilter, share: float = 1.0) -> None:
        """Move this filter's state and covariance ``share`` of the way to ``other``'s (a
        convex combination: 1 takes the other's wholly, 0 keeps this one's)."""
        x, P = self.x, self.P
        for i in range(N):
            x[i] += share * (other.x[i] - x[i])
            row, theirs = P[i], other.P[i]
            for j in range(N):
                row[j] += share * (theirs[j] - row[j])

    @property
    def mass(self) -> float:
        """M [kg]."""
        return self.x[0]

    @property
    def kappa(self) -> float:
        """The converter factor on the model's turbine torque."""
        return self.x[1]

    @property
    def grade_sine(self) -> float:
        """sin(theta) of the road grade, clamped to +-0.5 (a 58 % grade)."""
        return min(max(self.x[2], -0.5), 0.5)

    def std(self, index: int) -> float:
        """Standard deviation of state ``index`` (0 M, 1 kappa, 2 s, 3 b, 4 e)."""
        return math.sqrt(max(self.P[index][index], 0.0))

    def predict(self, dt: float, distance: float) -> None:
        """Random walks: M and kappa in time, the grade in distance travelled [m]; the torque
        error decays towards 0 with its correlation time (and its variance to its prior)."""
        P = self.P
        P[0][0] += self._q_mass * dt
        P[1][1] += self._q_kappa * dt
        P[2][2] += self._q_grade * distance
        if self._e_var > 0.0:
            phi = math.exp(-dt / self._e_time)
            self.x[4] *= phi
            for i in range(N - 1):
                P[i][4] *= phi
                P[4][i] = P[i][4]
            P[4][4] = phi * phi * P[4][4] + (1.0 - phi * phi) * self._e_var

    def drive_jacobian(self, u: float, a: float) -> tuple[float, ...]:
        """dh1/dx of the drive equation at the state."""
        m, kappa, s, _, e = self.x
        return (-(a + self._c * s), u * (1.0 + e), -m * self._c, 0.0, kappa * u)

    def drive_residual(self, u: float, d: float, a: float, grade_sine: float) -> float:
        """h1(x) at the state with the grade replaced by ``grade_sine`` [N m]: the unexplained
        load (a brake's torque shows here)."""
        m, kappa, _, _, e = self.x
        return kappa * u * (1.0 + e) - d - m * (a + self._c * grade_sine)

    def innovation_variance(self, h: tuple[float, ...], variance: float) -> float:
        """h P h' + R: the predicted variance of an innovation of Jacobian ``h``."""
        P = self.P
        return variance + sum(h[i] * P[i][j] * h[j] for i in range(N) for j in range(N))

    def update_drive(self, u: float, d: float, a: float, variance: float,
                     learn_slow: bool, hold_on_load: bool = False) -> tuple[float, float]:
        """Drive-equation update; M / kappa move only if ``learn_slow``; with ``hold_on_load``
        an unexplained load beyond :data:`SLOW_GATE` std (a brake coming on) updates nothing.
        Returns the residual [N m] and its predicted variance [N m^2]."""
        residual = self.drive_residual(u, d, a, self.x[2])
        h = self.drive_jacobian(u, a)
        S = self.innovation_variance(h, variance)
        outlier = residual * residual > SLOW_GATE * SLOW_GATE * S
        if hold_on_load and residual > 0.0 and outlier:
            return residual, S
        slow = learn_slow and not outlier
        # pseudo-measurement 0: innovation -residual
        self._update(h, -residual, variance, (slow, slow, True, True, True))
        return residual, S

    def update_accelerometer(self, specific_minus_wheel: float, variance: float) -> None:
        """Accelerometer update: the kinematic grade's ``g q`` [m/s^2] measures g s + b.

        A Schmidt update for M and kappa: the measurement (g s + b) has no M or kappa in it and
        moved them only through the cross-covariance the unexcited drive updates build, which
        lets a grade change read as kappa or mass outside the excitation monitor's rule (grade
        step at 1650 kg, kappa learned, with the accelerometer: kappa 0.926 after the step, T_L
        steady error 10 %, settling 24 s; 1.000, 0.31 %, 0.32 s with this update). M and kappa
        move only by excited drive updates."""
        innovation = specific_minus_wheel - (GRAVITY * self.x[2] + self.x[3])
        self._update((0.0, 0.0, GRAVITY, 1.0, 0.0), innovation, variance,
                     (False, False, True, True, True))

    def _update(self, h: tuple[float, ...], innovation: float, variance: float,
                allowed: tuple[bool, ...]) -> None:
        """Scalar update with gain rows zeroed where not ``allowed`` (Joseph form, any gain):
        P+ = P - K (P h)' - (P h) K' + S K K'."""
        P = self.P
        ph = [sum(P[i][j] * h[j] for j in range(N)) for i in range(N)]
        S = sum(h[i] * ph[i] for i in range(N)) + variance
        k = [ph[i] / S if allowed[i] else 0.0 for i in range(N)]
        x = self.x
        for i in range(N):
            x[i] += k[i] * innovation
        for i in range(N):
            row = P[i]
            ki, phi = k[i], ph[i]
            for j in range(i, N):
                value = row[j] - ki * ph[j] - phi * k[j] + S * ki * k[j]
                row[j] = value
                P[j][i] = value
