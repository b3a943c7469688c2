"""Input and output: frame sources, flight folders, result files (outside the flight core).

Readers check their input as a whole and raise :class:`saa.core.errors.InputError`
(``source``, ``meta``, ``table``, ``flight``); writers never leave a file or folder that
looks complete but is not (``atomic``), and never replace what is not saa's own output
(``outdir``); ``paths`` gives OpenCV names it can open. ``docs/reliability.md`` lists the
guarantees and their tests.
"""
