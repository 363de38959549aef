"""The lawnmower baseline: what a QGroundControl Survey user would fly, done carefully.

Ω (minus what is already covered) is split among the vehicles in proportion to their sweep capacity
2·r·v·T (guillotine cuts: strips and recursive splits, tried in many orders and orientations); each vehicle
flies boustrophedon lanes at most 2r apart over its region with Dubins turns, and leaves its lanes when the
shortest no-fly-avoiding route to the exit would otherwise arrive late; a vehicle that would arrive early
loiters at the exit. A seeded search over layouts (cut order and orientation, lane direction, lane order,
lane-end inset) scores each layout with a raster estimate of the fleet's coverage; the best few are then
measured exactly with :func:`tic3_mav.evaluate.evaluate` and the best one that keeps every hard constraint
wins.

Frame: local metres (x east, y north); headings in radians CCW from east; times in seconds from mission
start. Deterministic for a given problem and seed as long as the time budget is not what stops the search
(``max_layouts`` bounds it independently of the machine).
"""
