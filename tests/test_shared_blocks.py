"""Every `# [shared:<name>] begin/end` block must be byte-identical in every script that has it.

To change shared code, edit it in one script, then copy it to the others: `python tests/test_shared_blocks.py --write`
copies each block from the first file listed for it in REQUIRED. `--sizes` prints each script's lines by block.
"""

import difflib
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^[ \t]*# \[shared:(?P<name>[\w-]+)\] begin\n(?P<body>.*?)^[ \t]*# \[shared:(?P=name)\] end$", re.M | re.S)
ALL = ["explore_baseline.py", "supe.py", "online_traj_skill.py", "hilp_offline.py"]
# block -> the scripts that must carry it; the first one is the canonical copy
REQUIRED = {
    "args-common": ALL,
    "replay-buffer": ALL,
    "networks": ALL,
    "rnd": ALL,
    "skill-vae": ["supe.py", "online_traj_skill.py"],
    "segments": ["supe.py", "online_traj_skill.py", "hilp_offline.py"],
    "segment-returns": ["supe.py", "hilp_offline.py"],
    "reward-model": ["explore_baseline.py", "supe.py", "hilp_offline.py"],
    "rlpd-agent": ALL,
    "offline-labels": ["explore_baseline.py", "supe.py", "hilp_offline.py"],
    "evaluate": ALL,
    "checkpoint": ALL,
    "skills-file": ["supe.py", "online_traj_skill.py", "hilp_offline.py"],
    "seeding": ALL,
    "tracking": ALL,
    "logging": ALL,
}


def blocks(path):
    text = path.read_text()
    found = {}
    for match in BLOCK.finditer(text):
        assert match["name"] not in found, f"{path.name} has two [shared:{match['name']}] blocks"
        found[match["name"]] = match["body"]
    begins = re.findall(r"# \[shared:([\w-]+)\] begin", text)
    assert sorted(begins) == sorted(found), f"{path.name}: unmatched begin/end markers {sorted(set(begins) ^ set(found))}"
    return found


def check_blocks(folder, required, files):
    """Raise AssertionError when a required block is missing, differs between files, or is not listed."""
    parsed = {name: blocks(Path(folder) / name) for name in files}
    for block, owners in required.items():
        for name in owners:
            assert block in parsed[name], f"{name} lacks the [shared:{block}] block"
        canonical = parsed[owners[0]][block]
        for name in owners[1:]:
            if parsed[name][block] != canonical:
                diff = "".join(difflib.unified_diff(canonical.splitlines(True), parsed[name][block].splitlines(True),
                                                    owners[0], name))  # fmt: skip
                raise AssertionError(f"[shared:{block}] differs between {owners[0]} and {name}:\n{diff}")
    for name, found in parsed.items():  # a block that only one file has is not shared: it belongs in REQUIRED or nowhere
        for block in found:
            assert block in required, f"{name} has [shared:{block}], which REQUIRED does not list"


def test_blocks_present_and_identical():
    check_blocks(REPO, REQUIRED, ALL)


def test_the_check_catches_drift_and_missing_markers(tmp_path):
    a = "x = 1\n# [shared:demo] begin\ndef f():\n    return 1\n# [shared:demo] end\n"
    (tmp_path / "a.py").write_text(a)
    (tmp_path / "b.py").write_text(a.replace("return 1", "return 2"))
    (tmp_path / "c.py").write_text("x = 1\n")
    check_blocks(tmp_path, {"demo": ["a.py", "a.py"]}, ["a.py"])  # identical copies pass
    with pytest.raises(AssertionError, match="differs between a.py and b.py"):
        check_blocks(tmp_path, {"demo": ["a.py", "b.py"]}, ["a.py", "b.py"])
    with pytest.raises(AssertionError, match="c.py lacks the"):
        check_blocks(tmp_path, {"demo": ["a.py", "c.py"]}, ["a.py", "c.py"])
    with pytest.raises(AssertionError, match="REQUIRED does not list"):
        check_blocks(tmp_path, {}, ["a.py"])
    (tmp_path / "d.py").write_text("# [shared:demo] begin\nx = 1\n")
    with pytest.raises(AssertionError, match="unmatched"):
        blocks(tmp_path / "d.py")


def write():
    for block, files in REQUIRED.items():
        canonical = blocks(REPO / files[0])[block]
        for name in files[1:]:
            path = REPO / name
            text = path.read_text()
            pattern = re.compile(
                rf"(^[ \t]*# \[shared:{re.escape(block)}\] begin\n).*?(^[ \t]*# \[shared:{re.escape(block)}\] end$)",
                re.M | re.S,
            )
            path.write_text(pattern.sub(lambda m: m[1] + canonical + m[2], text, count=1))
            print(f"[shared:{block}] {files[0]} -> {name}")


def sizes():
    """A markdown table: each script's lines, its plumbing blocks, its algorithm blocks, and the rest (its own code)."""
    plumbing = ["args-common", "tasks", "load-dataset", "replay-buffer", "evaluate", "checkpoint", "skills-file"]
    plumbing += ["seeding", "tracking", "logging"]
    print("| script | lines | plumbing blocks | shared algorithm blocks | its own code, Args and main block |")
    print("|-|-|-|-|-|")
    for name in ALL:
        text = (REPO / name).read_text()
        total = text.count("\n")
        found = {block: body.count("\n") + 2 for block, body in blocks(REPO / name).items()}  # with the two markers
        shared_plumbing = sum(lines for block, lines in found.items() if block in plumbing)
        algorithm = sum(lines for block, lines in found.items() if block not in plumbing)
        print(f"| {name} | {total:,} | {shared_plumbing:,} | {algorithm:,} | {total - shared_plumbing - algorithm:,} |")


if __name__ == "__main__" and "--write" in sys.argv:
    write()
if __name__ == "__main__" and "--sizes" in sys.argv:
    sizes()
