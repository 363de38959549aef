"""The TIC³ receding-horizon planner (eq. 24): one integer program per stage over curvature sequences.

At a stage every vehicle due for a decision enumerates its feasible curvature sequences over the horizon
(:class:`~tic3_mav.plan.primitives.PrimitiveSet` steps between adjacent levels), pruning those that enter a
no-fly zone, leave Ω (when ``keep_inside_area``), come within d_safe of a same-altitude vehicle's committed
path, or can no longer reach the exit in time (terminal cost ∞, eqs. 25-26). One IP then picks a sequence per
vehicle (binary x), with cell variables y ≤ Σ x over the sequences that see the cell, maximising the newly
seen weight of Ω(k-1) minus the terminal costs and a cost-to-go; same-altitude sequence pairs closer than
d_safe at a sampled time exclude each other (x_a + x_b ≤ 1). The first ``execute_steps`` steps are flown,
Ω(k) is updated and the next stage begins. When no sequence keeps the exit reachable the vehicle flies its
final approach: a Dubins route around the no-fly zones (:mod:`tic3_mav.plan.dubins`), lengthened so that it
arrives within α_t of the exit time.

Vehicles may have different step lengths (a slow ship and a fast aircraft): stages are events, and a stage's
IP holds the vehicles whose step ends at that time. Cells only one vehicle's sequences can see enter that
vehicle's sequence coefficients directly, so the IP has y variables only for contested cells (an exact
reformulation); when no cell or conflict couples the deciding vehicles the IP separates and each vehicle's
part is solved by enumeration (also exact); small coupled IPs (``ip_enumerate_max`` combinations) are
enumerated too, larger ones go to CBC or HiGHS through PuLP.

Beyond the paper's terms (each can be switched off; the paper's plain RHC is ``regions = false,
cost_to_go = 0, heading_value = 0, thin_target = 0, intent_weight = 1, cell_inset = 1``):

- safety margins: same-altitude vehicles are planned d_safe + :func:`separation_margin_m` apart and every
  path (sequences, final approach) keeps :func:`no_fly_margin_m` from the no-fly zones; every step end keeps
  a clear turning circle so that the final approach always has a way out;
- per-vehicle discretisation (:func:`vehicle_setup`): the largest curvature level is 1/max(ρ, r_footprint),
  a step turns 90° at that level (at most T_i/24), so a half turn joins adjacent sweeps;
- corridor vehicles (slack v·T - d(entry, exit) below the footprint diameter, the paper's USV) get the best
  single-bend route and its swath reserved (:func:`allocate_regions`); ``allocation = "power"|"lp"`` also
  allots the rest of Ω to the other vehicles;
- a cost-to-go: the area swept uselessly while transiting from the end of a sequence to the nearest
  "thick" uncovered cell (one a footprint pass would see a fair share around) still reachable in time;
- a heading value (unseen cells straight ahead of a sequence's end) and shared intent (cells another
  vehicle plans to see over the rest of its chosen sequence are worth less to the others);
- a settings search (:func:`variants`, worker processes) and a best-response refinement (:func:`refine`:
  one vehicle, or its tail, re-planned with every other trajectory fixed, kept when exact coverage grows),
  both sized up front from the time budget with :func:`estimate_run_s` (deterministic: the clock only cuts
  a much slower machine short, and the plan says so).

Frame: local metres, seconds from mission start.
"""
