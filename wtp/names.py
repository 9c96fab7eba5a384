"""wtp's vocabulary, defined once: joint, frame and channel names, and the choices of modes, sources and kinds.

A foundation module (no imports): every stage and the CLI take their names and choices from
here, so that a program file, an MCAP channel and a CLI option say the same thing. These
strings are contracts (file formats, channels, options): extend them, do not rename them.
"""

JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
"""Joints of the LWR 4+, base to flange (the MJCF model's, Pinocchio's, program.json's, /joint_states')."""

N_JOINTS = len(JOINT_NAMES)

LINK_FRAMES = tuple(f"link{i}" for i in range(1, 8))
"""The arm's links, base to flange."""

FRAME_NAMES = ("flange", "ft_sensor", "tcp", "grasp", "tool_com")
"""Frames of the wrist and tool chain: flange -> ft_sensor -> tool (tcp, grasp, tool_com)."""

TF_FRAMES = LINK_FRAMES + ("ft_sensor", "tcp")
"""Child frames of `world` on /tf, in the order of the rows of `link_poses`."""

WRENCH_NAMES = ("raw", "noncontact", "contact", "contact_unthresholded", "operator_truth")
"""Wrenches recorded on /wrench/<name>, in the order of a (5, 6) `wrenches` array."""

COMPENSATION_MODES = ("none", "tare", "static", "full")
"""How the tool's wrench is removed from the sensor reading (wtp.control.compensation.CompensationMode)."""

MOTION_SOURCES = ("command", "kalman", "reference")
"""Where the compensation's tool motion comes from: the Kalman estimate of the measured joints,
or the admittance's own reference."""

OPERATORS = ("scripted", "keyboard", "viewer")
"""Who guides the arm in a teach session (`wtp teach --operator`): the program's script, a person at
the keyboard, or the mouse in the MuJoCo viewer."""

TIMING_METHODS = ("toppra", "ruckig", "recorded")
"""How a taught program is re-timed for replay (`wtp replay --timing`)."""

TRAJECTORY_METHODS = TIMING_METHODS + ("soft_start",)
"""Methods a trajectory can carry: the timing methods and the soft start to the first pose."""

POSE_KINDS = ("stop", "via")
"""Kinds of a program's significant poses: a stop (the arm rests) or a via point (passed moving)."""

KEYFRAME_KINDS = POSE_KINDS + ("mark",)
"""Kinds on /keyframes: the program's poses and the poses the operator marked."""

EVENT_KINDS = ("stop", "tare", "fault", "limit", "info", "mark")
"""Usual event kinds on /events (any non-empty string is accepted)."""

CALIBRATION_METHODS = ("ls", "tls")
"""Estimators of a dynamic tool calibration: least squares and total least squares."""

SWEEP_ENGINES = ("local", "dask", "ray")
"""Where `wtp sweep` runs its cases: this machine's processes, a Dask cluster, a Ray cluster (not supported yet)."""

EXPORT_FORMATS = ("csv", "ros2", "ros2-yaml", "krl")
"""What `wtp export` writes: CSV, a ROS 2 JointTrajectory as MCAP or YAML, a KUKA KRL program."""

EXPORT_DEFAULT_NAMES = {"csv": "trajectory.csv", "ros2": "trajectory_ros2.mcap", "ros2-yaml": "trajectory_ros2.yaml",
                        "krl": "wtp_program.src"}
"""`wtp export`'s file in DIR per format when no --out is given (krl also writes the .dat beside the .src)."""

MAX_JOBS = 1024
"""The most scenarios or cases `wtp batch` and `wtp sweep` run at a time (a process each)."""

MAX_LABEL_CHARS = 60
"""The longest mark label of a program (`steps[i].label`): it becomes a KRL comment (`wtp export --format
krl` keeps 60 characters), a plot's annotation and a table's cell, so a label is refused when longer
rather than cut where it is shown (5000 characters were accepted). program.json's `poses[i].label` is
read as written: earlier sessions wrote longer ones. A tool file's `name` has the same bound (a
program's `name` is at most 64: it names a folder)."""

MAX_SEED = 2**63 - 1
"""The largest seed (`--seed`, a program's `seed`): a signed 64-bit integer, as JSON readers, parquet and numpy
hold it."""
