"""The global layout: which vehicle sweeps which ground, in an order that ends at its exit.

TIC³'s receding-horizon IP sees a few steps ahead; on a large area that is myopic (vehicles meander over
ground another vehicle will see, then dash to the exit). This stage gives it the global view: every
vehicle gets a *guide route*, a polyline from its entry through free waypoints to its exit, and the
routes of the whole fleet are chosen together to maximise the area of Ω their footprints sweep (the union,
so overlap between vehicles costs what it should), subject to each vehicle's travel budget v·T (with an
allowance for its turns) and to no leg crossing a no-fly zone grown by the planned clearance plus the turn
radius.

The search is simulated annealing over the waypoints (move one, move a run of them, insert, delete), scored
incrementally on a square raster of Ω (pixel = a fifth of the smallest footprint radius, at most
:data:`MAX_PIXELS` pixels). Seeded and sized by an iteration count (not by the clock): the same problem and
seed give the same layout on any machine.

Frame: local metres (x east, y north); times in seconds.
"""
