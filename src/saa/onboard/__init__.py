"""On the aircraft: the autopilot link (MAVLink), the live monitor and the flight recorder.

Outside the flight core: these attach to a run (:func:`saa.runner.job.run`) as per-frame
observers ``(frame, result)``; :func:`saa.onboard.system.run_onboard` wires them for
``saa run --mavlink / --monitor / --record`` and ``saa record``. See ``docs/onboard.md``.
"""
