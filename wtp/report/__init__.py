"""`wtp report DIR`: how well a teach/replay folder did, as figures, plots and a self-contained page.

Reads DIR/program.json, DIR/teach.json, DIR/teach.mcap and, when a replay was run,
DIR/replay.mcap and DIR/trajectory.json. Writes DIR/report.json (the figures), DIR/plots/*.png and
DIR/report.html (the plots embedded as data URIs: it opens from disk, refers to nothing outside
itself). Everything is computed and rendered in memory first; then each file is written whole
(NAME.part beside it, renamed into place), report.json last.

Sections of report.json (every number finite or null; `DEFINITIONS` says how each is measured):

- `tracking` (paper Fig. 6; null until a replay exists): the replayed TCP against the taught
  one. `alignment` "time" for the `recorded` timing (the replay's program clock mapped onto the
  teach clock, piecewise linearly between the significant poses), "path" otherwise (each
  replayed sample against the nearest point of the taught TCP polyline). Position error [mm]
  (norm, and per world axis), orientation error [deg], keyframe reach [mm].
- `compensation` (Figs. 3-5): the contact wrench the controller estimated against the operator's
  true wrench, over the samples "while guided"; and `offline`, the errors every compensation
  mode would have made on the SAME recorded motion (the session's motion estimate re-run on the
  recorded joint positions and /joint_reference, `offline_motion` says which; `Compensator` on
  the recorded raw wrench), with `full_vs_static_ratio`.
- `teach`: every figure of DIR/teach.json, plus `keyframes` (poses in program.json) etc.
- `replay` (null until a replay exists): the timing, its duration against the taught one, the
  per-joint peak velocity and acceleration of the planned trajectory as a fraction of the
  limits it was planned with.
- `performance`: the teach session's real-time factor and control-tick cost.

Modules, in the order of the data: inputs (read and check the folder) -> compensation (offline
re-run of every mode, errors against the truth) and tracking (replayed against taught TCP) ->
build (every section, assembled and written) -> plots, html (the page), summary (the terminal
table); checks holds the definitions and the `[expect]` checks. The CLI glue is wtp.cli.report.

API: `write_report(directory) -> dict` (the report.json content), `check_report(report,
expect) -> list[str]` (wtp.report.checks: one line per figure that falls short),
`print_summary(report, console)` (wtp.report.summary).
"""
