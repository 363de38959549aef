"""Flying a plan: ground-station code that drives vehicles over MAVLink and measures what they flew.

- :mod:`tic3_mav.fly.replay`: the open-loop replay on the test range (:mod:`sim`): fleet up, upload, start,
  record, measure (``tic3 simulate``).
- :mod:`tic3_mav.fly.measure`: flown tracks, exit arrival, the flown checks (exact coverage via
  :mod:`tic3_mav.evaluate`).
- :mod:`tic3_mav.fly.result`, :mod:`tic3_mav.fly.document`: the result types and ``replay.json``.
- :mod:`tic3_mav.fly.specs`: the simulated vehicles for a plan folder's missions.
"""
