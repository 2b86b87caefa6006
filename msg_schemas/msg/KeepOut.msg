# A volume the lander's position must stay outside: the axis-aligned ellipsoid
# ((x - cx)/a)^2 + ((y - cy)/b)^2 + ((z - cz)/c)^2 >= 1, non-dimensional units, in the frame of the
# KeepOutArray that holds it. A dome on the ground (center z = 0, equal axes) is a rock; a tall thin one a tower.

geometry_msgs/Point center       # c
geometry_msgs/Vector3 semi_axes  # (a, b, c) along x, y, z, each > 0
