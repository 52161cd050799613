"""Waypoint paths the scenarios share."""

#: The corners of the paper's 60 m x 40 m waypoint rectangle (Fig. 5), counter-clockwise
#: from the south-west corner, centred on the origin.
RECTANGLE_60x40 = ((-30.0, -20.0), (30.0, -20.0), (30.0, 20.0), (-30.0, 20.0))
