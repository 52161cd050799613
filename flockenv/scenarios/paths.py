"""What the paper presets share: the waypoint rectangle and the real system's imperfections."""

#: The corners of the paper's 60 m x 40 m waypoint rectangle (Fig. 5), counter-clockwise
#: from the south-west corner, centred on the origin.
RECTANGLE_60x40 = ((-30.0, -20.0), (30.0, -20.0), (30.0, 20.0), (-30.0, 20.0))

#: The imperfections of the real flights (paper §II.C-D) that the presets of Figs. 5-7 fly
#: with, beside the defaults' radio delay of 0.4 ± 0.2 s, the copter's 1.5 s overall lag
#: (``tau_ctrl`` 1 s with a 0.45 s reaction time) and the defaults' wind.  Not in the paper as
#: numbers, so chosen: outages "in the range of seconds ... at random times" as one outage a
#: copter every 50 s on average, 2 s long on average.  The wind ("average wind speed was less
#: than 3 m/s" in Fig. 5's flight) is the default velocity noise, ``noise_sigma`` 0.2 m^2/s^3,
#: the outer noise of the group's own simulator (robotsim's default), whose stationary velocity
#: spread under the controller is sqrt(0.2 * 1 s) = 0.45 m/s per axis.
IMPERFECTIONS = dict(outage_rate=0.02, outage_duration=2.0)
