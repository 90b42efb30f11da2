"""Wave-dampening controllers of Stern et al. (2018), "Dissipation of
stop-and-go waves via control of autonomous vehicles: Field experiments",
Transportation Research Part C 89, 205-221: the FollowerStopper and the PI
controller with saturation, from the paper's equations.

Both command a speed; the acceleration handed to the run is the change to
that speed over one step, ``(v_cmd - v) / dt``, which the simulator then
clamps to [-5, 1] m/s² as for any vehicle. Each instance keeps the state of
one vehicle: give each controlled vehicle its own.
"""

from collections import deque

from .messages import Observation


class FollowerStopper:
    """Section 3.1. Three parabolic boundaries in the (gap, speed
    difference) plane, ``dx_k = dx0_k + dv_minus**2 / (2 d_k)`` with
    ``dv_minus = min(v_lead - v, 0)``, split the command between stopping
    and the desired speed ``desired`` (U):

    - gap <= dx_1: 0;
    - dx_1 < gap <= dx_2: ``w (gap - dx_1) / (dx_2 - dx_1)``;
    - dx_2 < gap <= dx_3: ``w + (U - w) (gap - dx_2) / (dx_3 - dx_2)``;
    - gap > dx_3: U;

    where ``w = min(max(v_lead, 0), U)``. (FLOW's implementation uses the
    vehicle's own speed in place of ``w`` in the third region's ``U - w``;
    this follows the paper.)
    """

    DX0 = (4.5, 5.25, 6.0)  # m
    DECELERATION = (1.5, 1.0, 0.5)  # m/s²

    def __init__(self, desired: float, dt: float = 0.1):
        self.desired = desired
        self.dt = dt

    def speed(self, o: Observation) -> float:
        dv_minus = min(o.predecessor_v - o.v, 0.0)
        dx1, dx2, dx3 = (x0 + dv_minus**2 / (2.0 * d) for x0, d in zip(self.DX0, self.DECELERATION))
        u = self.desired
        w = min(max(o.predecessor_v, 0.0), u)
        if o.gap <= dx1:
            return 0.0
        if o.gap <= dx2:
            return w * (o.gap - dx1) / (dx2 - dx1)
        if o.gap <= dx3:
            return w + (u - w) * (o.gap - dx2) / (dx3 - dx2)
        return u

    def __call__(self, o: Observation) -> float:
        return (self.speed(o) - o.v) / self.dt


class PISaturation:
    """Section 3.2. The target speed is the vehicle's own mean speed over
    the last ``window`` seconds (U), raised by up to ``catch_up`` when the
    gap is large: ``v_target = U + v_catch * min(max((gap - g_l) / (g_u -
    g_l), 0), 1)``. With ``dx_s = max(2 dv, 4)`` (dv = v_lead - v), ``alpha
    = min(max((gap - dx_s) / gamma, 0), 1)`` and ``beta = 1 - alpha / 2``,
    the command is ``v_cmd = beta (alpha v_target + (1 - alpha) v_lead) +
    (1 - beta) v_cmd_previous``: near the leader it follows the leader's
    speed, far from it the saturated target, and it filters the change."""

    def __init__(self, dt: float = 0.1, window: float = 38.0, g_l: float = 7.0, g_u: float = 30.0,
                 catch_up: float = 1.0, gamma: float = 2.0):
        self.dt = dt
        self.history = deque(maxlen=max(1, int(round(window / dt))))
        self.g_l, self.g_u, self.catch_up, self.gamma = g_l, g_u, catch_up, gamma
        self.command = None

    def speed(self, o: Observation) -> float:
        self.history.append(o.v)
        mean = sum(self.history) / len(self.history)
        target = mean + self.catch_up * min(max((o.gap - self.g_l) / (self.g_u - self.g_l), 0.0), 1.0)
        dx_s = max(2.0 * (o.predecessor_v - o.v), 4.0)
        alpha = min(max((o.gap - dx_s) / self.gamma, 0.0), 1.0)
        beta = 1.0 - 0.5 * alpha
        previous = o.v if self.command is None else self.command
        self.command = beta * (alpha * target + (1.0 - alpha) * o.predecessor_v) + (1.0 - beta) * previous
        return self.command

    def __call__(self, o: Observation) -> float:
        return (self.speed(o) - o.v) / self.dt
