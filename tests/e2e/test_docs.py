#!/usr/bin/env python3
# h3d-test: needs mapper
"""The manual (README.md, docs/*.md) against the program it describes.

Fails when
1. a `<!-- h3d-help: CMD -->` block differs from the current `h3d CMD --help` (the diff is printed;
   run scripts/update_docs.py), names a command the program does not have, or is malformed;
2. a subcommand (of `h3d --help`, and of `h3d corpus --help`, `h3d bvh --help`, ...) has no block in
   any page;
3. the help text depends on the terminal: `h3d CMD --help` under a pseudo-terminal 40 and 250
   columns wide must print what it prints into a pipe (the blocks are made from the pipe);
4. an option written in the prose or examples of a page (`--name`) is an option of no h3d command
   (options of other tools, e.g. sbatch's, are listed in OTHER_TOOLS_OPTIONS); and in an example
   that runs `h3d CMD ...` (a code block or `code span`), an option that CMD does not have;
5. a relative link (or image) of README.md or docs/*.md points to a missing file, or to a heading
   (#anchor) that the target page does not have;
6. a page of docs/ is not linked from docs/README.md, the manual's index;
7. README.md is larger than 12,500 bytes, or does not start with its two commands
   (`bash scripts/demo.sh`, `bash scripts/test.sh`) in a sh block;
8. a `<!-- stale` marker is left in README.md or docs/ (each is listed with its file and line: a
   figure the maintainer must re-measure and fill in).

Uses $H3D_BIN and $H3D_SOURCE_DIR (default: this checkout); Debian's python3, standard library only.
"""

import fcntl
import importlib.util
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import h3dtest  # noqa: E402
from h3dtest import H3D, check, finish  # noqa: E402

SRC = os.environ.get("H3D_SOURCE_DIR") or os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__))))
README_LIMIT = 12500

# Options of other programs that the pages show (Slurm's sbatch in scale-out.md, CMake, CTest, Google
# Benchmark binaries, the linker). An h3d option is never listed here.
OTHER_TOOLS_OPTIONS = {
    "--array", "--cpus-per-task", "--time", "--job-name", "--parsable", "--dependency", "--wrap",  # sbatch
    "--install", "--prefix", "--build", "--target", "--test-dir", "--output-on-failure",  # cmake, ctest
    "--benchmark_filter", "--benchmark_format",  # Google Benchmark
    "--as-needed",  # ld
}

OPTION_RE = re.compile(r"(?<![\w-])--[A-Za-z][\w-]*")


def load_update_docs():
    path = os.path.join(SRC, "scripts", "update_docs.py")
    spec = importlib.util.spec_from_file_location("update_docs", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def rel(path):
    return os.path.relpath(path, SRC)


def pty_runner(columns):
    """runner(argv) for update_docs.run_help: the program's stdout and stderr on a pseudo-terminal
    of the given width."""
    def run(argv):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, columns, 0, 0))
        env = dict(os.environ, COLUMNS=str(columns))
        p = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
        os.close(slave)
        chunks = []
        while True:
            r, _, _ = select.select([master], [], [], 30)
            if not r:
                p.kill()
                break
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the program closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        os.close(master)
        rc = p.wait()
        return rc, b"".join(chunks).decode("utf-8", "replace"), ""
    return run


def split_markdown(text):
    """(prose lines, code lines) of a page, each as (line number, text); the h3d-help blocks are in
    neither. Fenced code is ``` or ~~~."""
    prose, code = [], []
    in_fence, in_help, fence = False, False, ""
    for n, line in enumerate(text.split("\n"), 1):
        if line.startswith("<!-- h3d-help:"):
            in_help = True
            continue
        if in_help:
            if line == "<!-- /h3d-help -->":
                in_help = False
            continue
        stripped = line.lstrip()
        if not in_fence and (stripped.startswith("```") or stripped.startswith("~~~")):
            in_fence, fence = True, stripped[:3]
            continue
        if in_fence:
            if stripped.startswith(fence):
                in_fence = False
            else:
                code.append((n, line))
            continue
        prose.append((n, line))
    return prose, code


def code_spans(line):
    return re.findall(r"`([^`]+)`", line)


def h3d_invocations(text):
    """Each `h3d WORDS ... ` command in a line of shell (or a code span): the text from `h3d` up to
    the next shell separator or comment."""
    out = []
    for m in re.finditer(r"(?<![\w.$-])h3d(?=\s+\S)", text):
        rest = text[m.end():]
        cut = re.search(r"\s#|&&|\|\||[|;]|(?<![\w.$-])h3d\s", rest)
        out.append(rest[:cut.start()] if cut else rest)
    return out


def command_of(args, helps):
    """The longest command path that the invocation's leading words name, () for the program."""
    words = args.split()
    best = ()
    for k in range(1, min(3, len(words)) + 1):
        if tuple(words[:k]) in helps:
            best = tuple(words[:k])
    return best


def github_anchors(text):
    """The #anchors GitHub makes of a page's headings (lower case, punctuation dropped except - and
    _, spaces to -, repeats numbered)."""
    seen, anchors = {}, set()
    _prose, _code = split_markdown(text)
    for _n, line in _prose:
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        title = re.sub(r"<[^>]+>", "", m.group(1)).replace("`", "")
        slug = re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")
        k = seen.get(slug, 0)
        seen[slug] = k + 1
        anchors.add(slug if k == 0 else f"{slug}-{k}")
    return anchors


def main():
    h3dtest.require_h3d()
    ud = load_update_docs()
    pages = ud.pages(SRC)
    readme = os.path.join(SRC, "README.md")
    texts = {}
    for p in pages:
        with open(p, encoding="utf-8") as f:
            texts[p] = f.read()
    check(readme in texts, "README.md exists")
    check(any(rel(p).startswith("docs" + os.sep) for p in pages), "docs/*.md pages exist")

    # 1-2. the --help blocks
    try:
        helps, leaves = ud.command_tree(H3D)
    except ud.DocsError as e:
        check(False, f"the program's --help: {e}")
        return finish("docs")
    check(len(leaves) >= 10, f"the program lists its subcommands (found {len(leaves)})")
    documented = {}
    for p in pages:
        try:
            blocks = ud.find_blocks(rel(p), texts[p])
        except ud.DocsError as e:
            check(False, str(e))
            continue
        for words, _first, _end, body, lineno in blocks:
            name = " ".join(("h3d",) + words)
            documented.setdefault(words, []).append(f"{rel(p)}:{lineno}")
            if words not in helps:
                check(False, f"{rel(p)}:{lineno}: a block of `{name}`, which the program does not have")
                continue
            if body != helps[words]:
                print(ud.diff(body, helps[words], f"{rel(p)}:{lineno} {name} --help"))
                check(False, f"{rel(p)}:{lineno}: the block of `{name} --help` differs from the "
                      "program's output: run scripts/update_docs.py")
    for words in leaves:
        check(words in documented, f"`h3d {' '.join(words)}` has a --help block in some page of docs/")
    print(f"{sum(len(v) for v in documented.values())} --help blocks for {len(leaves)} subcommands")

    # 3. the help text does not depend on the terminal
    try:
        for fd in pty.openpty():
            os.close(fd)
        have_pty = True
    except OSError as e:
        print(f"no pseudo-terminal here ({e}): the terminal-width check is skipped")
        have_pty = False
    for columns in (40, 250) if have_pty else ():
        runner = pty_runner(columns)
        for words in sorted(helps):
            try:
                text = ud.run_help(H3D, list(words), runner)
            except ud.DocsError as e:
                check(False, f"under a {columns}-column terminal: {e}")
                continue
            check(text == helps[words], f"`h3d {' '.join(words)} --help` on a {columns}-column terminal "
                  "prints what it prints into a pipe")

    # 4. options named in the pages exist
    per_command = {w: ud.options_of(t) for w, t in helps.items()}
    all_options = set().union(*per_command.values())
    check({"--help", "--output", "--shard", "--mode"} <= all_options,
          "the options are read from the help texts")
    for p in pages:
        prose, code = split_markdown(texts[p])
        for n, line in prose + code:
            for opt in OPTION_RE.findall(line):
                check(opt in all_options or opt in OTHER_TOOLS_OPTIONS,
                      f"{rel(p)}:{n}: {opt} is an option of no h3d command")
        # Examples: shell lines (continuations joined) and code spans that run h3d.
        examples, joined, start = [], "", 0
        for n, line in code:
            if not joined:
                start = n
            if line.rstrip().endswith("\\"):
                joined += line.rstrip()[:-1] + " "
                continue
            examples.append((start, joined + line))
            joined = ""
        if joined:
            examples.append((start, joined))
        examples += [(n, span) for n, line in prose for span in code_spans(line)]
        for n, ex in examples:
            for args in h3d_invocations(ex):
                words = command_of(args, helps)
                own = per_command[words]
                for opt in OPTION_RE.findall(args):
                    if opt in all_options:
                        check(opt in own, f"{rel(p)}:{n}: `h3d {' '.join(words)}` has no option {opt}"
                              f" (in `h3d {args.strip()}`)")

    # 5. relative links
    anchors = {}

    def anchors_of(path):
        if path not in anchors:
            with open(path, encoding="utf-8") as f:
                anchors[path] = github_anchors(f.read())
        return anchors[path]

    for p in pages:
        prose, _code = split_markdown(texts[p])
        for n, line in prose:
            bare = re.sub(r"`[^`]*`", "", line)
            targets = re.findall(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", bare)
            targets += re.findall(r"^\s*\[[^\]]+\]:\s*(\S+)", bare)
            targets += re.findall(r"(?:href|src)=\"([^\"]+)\"", bare)
            for t in targets:
                if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", t):
                    continue  # https:, mailto:, ...
                path, _, frag = t.partition("#")
                target = os.path.normpath(os.path.join(os.path.dirname(p), path)) if path else p
                if not check(os.path.exists(target), f"{rel(p)}:{n}: link to {t}: no file {rel(target)}"):
                    continue
                if frag and target.endswith(".md"):
                    check(frag in anchors_of(target),
                          f"{rel(p)}:{n}: link to {t}: {rel(target)} has no heading #{frag}")

    # 6. every docs page is in the index
    index = os.path.join(SRC, "docs", "README.md")
    if check(index in texts, "docs/README.md (the index) exists"):
        linked = set(re.findall(r"\]\(([^)#\s]+)", texts[index]))
        for p in pages:
            if os.path.dirname(p) == os.path.dirname(index) and p != index:
                check(os.path.basename(p) in linked, f"docs/README.md links to {rel(p)}")

    # 7. README.md: small, and its two commands first
    if readme in texts:
        size = len(texts[readme].encode("utf-8"))
        print(f"README.md: {size} bytes")
        check(size <= README_LIMIT, f"README.md is at most {README_LIMIT} bytes (it has {size})")
        m = re.match(r"\A# [^\n]+\n+```sh\n(.*?)\n```", texts[readme], re.S)
        first = m.group(1).split("\n") if m else []
        check([ln.split("#")[0].strip() for ln in first] == ["bash scripts/demo.sh", "bash scripts/test.sh"],
              "README.md starts (after its title) with the sh block of `bash scripts/demo.sh` and "
              "`bash scripts/test.sh`")

    # 8. stale markers
    stale = []
    for p in pages:
        for n, line in enumerate(texts[p].split("\n"), 1):
            if re.search(r"<!--\s*stale", line, re.I):
                stale.append(f"{rel(p)}:{n}: {line.strip()[:160]}")
    for s in stale:
        print("stale:", s)
    check(not stale, f"no stale marker left ({len(stale)} found: re-measure each figure, write it in and "
          "remove the marker)")
    finish("docs")


if __name__ == "__main__":
    main()
