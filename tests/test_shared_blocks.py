"""Every `# [shared:<name>] begin/end` block must be byte-identical in every script that has it.

To change shared code, edit it in one script, then copy it to the others:
    python tests/test_shared_blocks.py --write supe.py
copies every block of supe.py that the other scripts hold in another version. It never overwrites an edit silently:
a block that another script also edited (its copy is neither the edited one nor the version the rest still hold) is
refused, naming which scripts hold which version. `--sizes` prints each script's lines by block.
"""

import difflib
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BLOCK = re.compile(
    r"^[ \t]*# \[shared:(?P<name>[\w-]+)\] begin\n(?P<body>.*?)^[ \t]*# \[shared:(?P=name)\] end$",
    re.M | re.S,
)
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
    "seeding": ALL,
    "evaluation": ALL,
    "episode-start": ALL,
    "episode-end": ALL,
    "rnd-step": ALL,
}


def blocks(path):
    text = path.read_text()
    found = {}
    for match in BLOCK.finditer(text):
        assert match["name"] not in found, f"{path.name} has two [shared:{match['name']}] blocks"
        found[match["name"]] = match["body"]
    begins = re.findall(r"# \[shared:([\w-]+)\] begin", text)
    assert sorted(begins) == sorted(found), (
        f"{path.name}: unmatched begin/end markers {sorted(set(begins) ^ set(found))}"
    )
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
                raise AssertionError(
                    f"[shared:{block}] differs between {owners[0]} and {name}:\n{diff}"
                )
    # a block that only one file has is not shared: it belongs in REQUIRED or nowhere
    for name, found in parsed.items():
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


def replace_block(path, block, body):
    pattern = rf"(^[ \t]*# \[shared:{re.escape(block)}\] begin\n).*?(^[ \t]*# \[shared:{re.escape(block)}\] end$)"
    text = path.read_text()
    path.write_text(re.sub(pattern, lambda m: m[1] + body + m[2], text, count=1, flags=re.M | re.S))


def committed_blocks(folder, name):
    """The blocks of a script as last committed, or None outside a git checkout."""
    shown = subprocess.run(
        ["git", "-C", str(folder), "show", f"HEAD:{name}"], capture_output=True, text=True
    )
    return (
        {match["name"]: match["body"] for match in BLOCK.finditer(shown.stdout)}
        if shown.returncode == 0
        else None
    )


def write(source, folder=REPO, required=REQUIRED):
    """Copy the blocks of `source` (the script that was edited) to the other scripts that hold them. A copy is replaced
    only where it is still the committed version: a copy edited too is refused for every script, and reported."""
    committed = committed_blocks(folder, source)
    if committed is None:
        print(
            f"refused: {folder} is not a git checkout, so an edit cannot be told from an old copy",
            file=sys.stderr,
        )
        return False
    copied, refused = [], []
    for block, owners in required.items():
        if source not in owners:
            continue
        edited, base = blocks(Path(folder) / source)[block], committed.get(block)
        others = {name: blocks(Path(folder) / name).get(block) for name in owners if name != source}
        stale = [name for name, body in others.items() if body != edited]
        if not stale:
            continue
        # neither the edit nor the committed version
        second = [name for name in stale if others[name] != base]
        if second:
            refused.append(
                f"[shared:{block}] of {', '.join(second)} was edited too (or is missing): merge by hand"
            )
            continue
        for name in stale:
            replace_block(Path(folder) / name, block, edited)
        copied.append(f"[shared:{block}] {source} -> {', '.join(stale)}")
    print("\n".join(copied) or f"nothing to copy: every block of {source} is the same everywhere")
    for line in refused:
        print(f"refused: {line}", file=sys.stderr)
    return not refused


def test_write_copies_an_edit_and_refuses_to_overwrite_a_second_one(tmp_path, capsys):
    body = "def f():\n    return 1\n"
    for name in ("a.py", "b.py", "c.py"):
        (tmp_path / name).write_text(f"# [shared:demo] begin\n{body}# [shared:demo] end\n")
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "blocks"], check=True)
    required = {"demo": ["a.py", "b.py", "c.py"]}
    replace_block(tmp_path / "b.py", "demo", body.replace("1", "2"))  # the edit
    assert write("b.py", tmp_path, required)
    assert all("return 2" in (tmp_path / name).read_text() for name in ("a.py", "c.py"))
    assert "[shared:demo] b.py -> a.py, c.py" in capsys.readouterr().out
    subprocess.run([*git, "commit", "-qam", "the edit"], check=True)
    replace_block(tmp_path / "a.py", "demo", body.replace("1", "3"))  # two edits, a.py's and c.py's
    replace_block(tmp_path / "c.py", "demo", body.replace("1", "4"))
    assert not write("a.py", tmp_path, required)
    assert (
        "return 4" in (tmp_path / "c.py").read_text()
        and "return 2" in (tmp_path / "b.py").read_text()
    )
    assert "[shared:demo] of c.py was edited too" in capsys.readouterr().err
    # two owners, both edited: the other edit is kept
    replace_block(tmp_path / "b.py", "demo", body.replace("1", "5"))
    assert (
        not write("a.py", tmp_path, {"demo": ["a.py", "b.py"]})
        and "return 5" in (tmp_path / "b.py").read_text()
    )


def sizes():
    """A markdown table: each script's lines, its plumbing blocks, its algorithm blocks, and the rest (its own code)."""
    plumbing = [
        "args-common",
        "replay-buffer",
        "seeding",
        "evaluation",
        "episode-start",
        "episode-end",
    ]
    print(
        "| script | lines | plumbing blocks | shared algorithm blocks | its own code, Args and main block |"
    )
    print("|-|-|-|-|-|")
    for name in ALL:
        text = (REPO / name).read_text()
        total = text.count("\n")
        # with the two markers
        found = {block: body.count("\n") + 2 for block, body in blocks(REPO / name).items()}
        shared_plumbing = sum(lines for block, lines in found.items() if block in plumbing)
        algorithm = sum(lines for block, lines in found.items() if block not in plumbing)
        print(
            f"| {name} | {total:,} | {shared_plumbing:,} | {algorithm:,} | {total - shared_plumbing - algorithm:,} |"
        )


if __name__ == "__main__" and "--write" in sys.argv:
    source = (
        sys.argv[sys.argv.index("--write") + 1]
        if sys.argv.index("--write") + 1 < len(sys.argv)
        else None
    )
    if source not in ALL:
        print(
            f"error: --write needs the script you edited, one of {', '.join(ALL)}", file=sys.stderr
        )
        sys.exit(2)
    sys.exit(0 if write(source) else 1)
if __name__ == "__main__" and "--sizes" in sys.argv:
    sizes()
