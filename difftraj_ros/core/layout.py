"""The one trajectory layout used everywhere in the package.

A trajectory is a ``(K, 17)`` float array: K nodes uniformly spaced in time over ``[0, t_f]``,
channels ``[r(3), v(3), q(4), omega(3), m, T(3)]`` exactly as the paper's matrix z.

- ``r``, ``v``: position and velocity in the inertial frame, z up (REP-103), non-dimensional.
- ``q``: body attitude in the inertial frame as a Hamilton quaternion ``[w, x, y, z]``
  (``v_I = q ⊗ v_B ⊗ q*``).
- ``omega``: body angular rate in the body frame, rad per non-dimensional time.
- ``m``: mass. ``T``: body-frame thrust, first-order hold between nodes.

The SCvx state is the first 14 channels, the control the last 3.
"""

R = slice(0, 3)
V = slice(3, 6)
Q = slice(6, 10)
W = slice(10, 13)
M = 13
T = slice(14, 17)

STATE_DIM = 14
CONTROL_DIM = 3
CHANNELS = STATE_DIM + CONTROL_DIM

CHANNEL_NAMES = (
    "r_x", "r_y", "r_z",
    "v_x", "v_y", "v_z",
    "q_w", "q_x", "q_y", "q_z",
    "w_x", "w_y", "w_z",
    "m",
    "T_x", "T_y", "T_z",
)


def channel_index(name_or_index):
    """Channel index from a name such as ``"r_x"`` or an integer 0–16."""
    if isinstance(name_or_index, str):
        if name_or_index not in CHANNEL_NAMES:
            raise ValueError(f"unknown channel {name_or_index!r}; expected one of {CHANNEL_NAMES}")
        return CHANNEL_NAMES.index(name_or_index)
    index = int(name_or_index)
    if not 0 <= index < CHANNELS:
        raise ValueError(f"channel index {index} out of range 0..{CHANNELS - 1}")
    return index

# Named parts of the channels above (use these instead of raw indices).
R_XY = slice(0, 2)        # horizontal position (landing-site coordinates at the last node)
R_Z = 2                   # altitude
Q_XY = slice(7, 9)        # quaternion x, y parts (tilt = acos(1 − 2‖q_xy‖²))
W_XY = slice(10, 12)      # body roll and pitch rates
T_XY = slice(14, 16)      # lateral body thrust
STATE = slice(0, STATE_DIM)
CONTROL = slice(STATE_DIM, CHANNELS)
TOUCHDOWN = slice(2, 13)  # what a touchdown fixes: altitude, velocity, attitude and rate (not x, y)

HORIZON = 20              # K of the paper (Table 2); models and problems carry their own K
