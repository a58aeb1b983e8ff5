"""The whole wing in closed loop: twelve servos on twelve stations (issue 25).

scenario (spanwise shape references, the gust, the shipped whole_wing.toml), identify (the
12 x 12 static map and the plays, through the sensor), controllers (ff, decentralised,
multivariable, pid), case (one run and its figures), table (every controller on every
reference over seeds), plots (spanwise heat maps, per-station error).
"""
