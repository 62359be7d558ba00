"""Physical constants shared by every stage."""

GRAVITY_M_S2 = 9.81  # standard gravity [m/s^2]; Newton and MuJoCo simulate with the same value
