"""What every run of the four method scripts does the same way. For now: the flag-range check."""

import importlib.util
import os

from tasks import fail


def check_flags(args, ranges):
    """Refuse a numeric flag outside the interval of values that mean something (NaN and inf included)."""
    for field, interval in ranges.items():
        value = getattr(args, field)
        if value is None:
            continue
        low, high = (float(bound) for bound in interval[1:-1].split(","))
        above = low <= value if interval[0] == "[" else low < value
        below = value <= high if interval[-1] == "]" else value < high
        if not (above and below):
            fail(f"--{field.replace('_', '-')} {value} is outside {interval}")
    if args.num_min_qs is not None and args.num_min_qs > args.num_qs:
        fail(f"--num-min-qs {args.num_min_qs} exceeds --num-qs {args.num_qs}")
    offline_ratio = getattr(args, "offline_ratio", 0.0)  # a minibatch's split must give each source it names a row
    offline_rows = round(args.batch_size * offline_ratio)
    if (offline_ratio > 0 and offline_rows == 0) or (offline_ratio < 1 and offline_rows == args.batch_size):
        fail(f"--offline-ratio {offline_ratio} of --batch-size {args.batch_size} leaves no offline or no online row")
    if args.dataset_id is not None and args.dataset_path is not None:
        fail("--dataset-id and --dataset-path both name the offline data: pass one")
    if os.sep in args.exp_name or args.exp_name in ("", ".", ".."):
        fail(f"--exp-name {args.exp_name!r} must be a plain name: it becomes part of the run folder's name")
    for flag, module in (("--track", "wandb"), ("--capture-video", "moviepy")):
        if getattr(args, flag[2:].replace("-", "_")) and importlib.util.find_spec(module) is None:
            fail(f"{flag} needs {module}: pip install {module}")
