#!/usr/bin/python3
"""Regenerates the `--help` blocks of README.md and docs/*.md in place.

A block is the exact output of `h3d CMD --help` between two markers, e.g. for `h3d bvh import`:

    <!-- h3d-help: bvh import -->
    ```text
    ...
    ```
    <!-- /h3d-help -->

Usage: python3 scripts/update_docs.py [H3D_BIN]   (default: build/release/cli/h3d)

The program path in the "Usage:" lines is written as `h3d`, whatever the build; CLI11 wraps the
help at fixed widths, so the text does not depend on the terminal (tests/e2e/test_docs.py checks
both, and that every block is current). Exit 0 when every block was regenerated (a subcommand
without a block is reported, not an error), 1 on an error (program missing, a block malformed or
naming an unknown command). Debian's python3, standard library only; tests/e2e/test_docs.py
imports this file.
"""

import difflib
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_BIN = os.path.join(ROOT, "build", "release", "cli", "h3d")
OPEN_RE = re.compile(r"^<!-- h3d-help: ([a-z0-9][a-z0-9 -]*?) -->$")
FENCE_OPEN = "```text"
FENCE_CLOSE = "```"
CLOSE = "<!-- /h3d-help -->"


class DocsError(Exception):
    """A malformed block, a failing --help, an unusable program."""


def pages(root=ROOT):
    """README.md and every docs/*.md, sorted: the pages that may hold blocks."""
    out = [os.path.join(root, "README.md")]
    docs = os.path.join(root, "docs")
    if os.path.isdir(docs):
        out += sorted(os.path.join(docs, n) for n in os.listdir(docs) if n.endswith(".md"))
    return [p for p in out if os.path.isfile(p)]


def normalise(text, program):
    """The help text as the pages hold it: line ends \\n, no trailing blanks, the program path of
    every "Usage:" line replaced by `h3d`."""
    usage = re.compile(r"^Usage: (?:" + re.escape(program) + r"|\S*h3d)(?= |$)")
    lines = [usage.sub("Usage: h3d", line.rstrip()) for line in text.replace("\r\n", "\n").split("\n")]
    while lines and not lines[-1]:
        lines.pop()
    while lines and not lines[0]:
        lines.pop(0)
    return "\n".join(lines) + "\n"


def run_help(program, words, runner=None):
    """Normalised output of `program WORDS --help`. runner(argv) -> (returncode, stdout, stderr)
    may replace subprocess (the test runs it under a terminal)."""
    argv = [program, *words, "--help"]
    if runner is None:
        r = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           errors="replace", stdin=subprocess.DEVNULL)
        rc, out, err = r.returncode, r.stdout, r.stderr
    else:
        rc, out, err = runner(argv)
    name = " ".join(["h3d", *words, "--help"])
    if rc != 0:
        raise DocsError(f"`{name}` exited {rc}: {(err or out).strip()[:300]}")
    text = normalise(out, program)
    if any(line.startswith("```") for line in text.split("\n")):
        raise DocsError(f"`{name}` prints a line starting with ``` (it would end the block early)")
    return text


def subcommands(help_text):
    """Names listed in a help text's "Subcommands:" section (two-space indent, name first)."""
    names, inside = [], False
    for line in help_text.split("\n"):
        if line.startswith("Subcommands:"):
            inside = True
            continue
        if inside:
            if line and not line.startswith(" "):
                break
            m = re.match(r"^  ([a-z][a-z0-9-]*)(?:\s|$)", line)
            if m:
                names.append(m.group(1))
    return names


def command_tree(program):
    """{words tuple: help text} of the program itself (()), every subcommand and every
    sub-subcommand, and the list of leaves (commands without subcommands of their own)."""
    helps, leaves = {}, []

    def visit(words):
        text = run_help(program, list(words))
        helps[words] = text
        subs = subcommands(text)
        if words and not subs:
            leaves.append(words)
        for s in subs:
            visit(words + (s,))

    visit(())
    return helps, leaves


def options_of(help_text):
    """The options a help text defines: its Options: lines, `-x,--name` or `--name` at the
    two-space indent (descriptions that mention options are indented further)."""
    return set(re.findall(r"^  (?:-[A-Za-z],)?(--[A-Za-z0-9][\w-]*)", help_text, re.M))


def find_blocks(path, text):
    """[(command words, first body line index, end line index exclusive, body text, line number of
    the opening marker)] of a page; raises DocsError for a malformed block."""
    lines = text.split("\n")
    blocks, i = [], 0
    while i < len(lines):
        m = OPEN_RE.match(lines[i])
        if not m:
            if lines[i].startswith("<!-- h3d-help") or lines[i] == CLOSE:
                raise DocsError(f"{path}:{i + 1}: malformed or stray h3d-help marker: {lines[i]!r}")
            i += 1
            continue
        words = tuple(m.group(1).split())
        start = i
        if i + 1 >= len(lines) or lines[i + 1] != FENCE_OPEN:
            raise DocsError(f"{path}:{start + 1}: `{FENCE_OPEN}` must follow the h3d-help marker")
        j = i + 2
        while j < len(lines) and lines[j] != FENCE_CLOSE:
            if OPEN_RE.match(lines[j]) or lines[j] == CLOSE:
                break
            j += 1
        if j >= len(lines) or lines[j] != FENCE_CLOSE or j + 1 >= len(lines) or lines[j + 1] != CLOSE:
            raise DocsError(f"{path}:{start + 1}: block of `h3d {' '.join(words)}` not closed by "
                            f"``` and {CLOSE}")
        body = "\n".join(lines[i + 2:j]) + "\n" if j > i + 2 else ""
        blocks.append((words, i + 2, j, body, start + 1))
        i = j + 2
    return blocks


def regenerate(text, path, helps):
    """The page with every block's body replaced by helps[words]; raises DocsError for a block of
    a command that does not exist."""
    lines = text.split("\n")
    for words, first, end, _body, lineno in reversed(find_blocks(path, text)):
        if words not in helps:
            raise DocsError(f"{path}:{lineno}: block of `h3d {' '.join(words)}`, which is not a "
                            "subcommand of the program")
        lines[first:end] = helps[words].rstrip("\n").split("\n")
    return "\n".join(lines)


def diff(old, new, what):
    return "".join(difflib.unified_diff(old.splitlines(True), new.splitlines(True),
                                        f"{what} (page)", f"{what} (--help now)"))


def main(argv):
    if len(argv) > 2 or (len(argv) == 2 and argv[1] in ("-h", "--help")):
        print(__doc__.strip())
        return 0 if len(argv) == 2 else 2
    program = argv[1] if len(argv) == 2 else DEFAULT_BIN
    if not os.access(program, os.X_OK):
        print(f"update_docs: {program} is not an executable (build first, or name the h3d program)",
              file=sys.stderr)
        return 1
    try:
        helps, leaves = command_tree(program)
        documented = set()
        for path in pages():
            with open(path, encoding="utf-8") as f:
                text = f.read()
            documented |= {b[0] for b in find_blocks(path, text)}
            new = regenerate(text, path, helps)
            rel = os.path.relpath(path, ROOT)
            if new != text:
                with open(path, "w", encoding="utf-8") as f:
                    f.write(new)
                print(f"updated {rel}")
    except DocsError as e:
        print(f"update_docs: {e}", file=sys.stderr)
        return 1
    for words in leaves:
        if words not in documented:
            print(f"update_docs: note: `h3d {' '.join(words)}` has no block in any page; add "
                  f"<!-- h3d-help: {' '.join(words)} --> to its page", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
