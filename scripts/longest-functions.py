#!/usr/bin/env python3
"""Lists the longest function bodies in C++ sources, for keeping them short.

  scripts/longest-functions.py [--top N] [DIR ...]   (default: core server client proto)

A function is a top-level statement of a .cc file (namespaces do not count
as levels) with "(" before its opening brace, up to the matching brace.
Lambdas are counted within their function; methods defined inside a class
body are not listed. A heuristic, not a parser; tests are left out.
"""
import argparse
import pathlib
import re

def functions(path):
    """Yields (name, first line, body lines) of each top-level definition."""
    lines = path.read_text(errors="replace").splitlines()
    depth = 0        # brace depth, not counting namespaces and extern blocks
    statement = []   # lines of the statement being read at depth 0
    start = None
    for i, line in enumerate(lines):
        code = line.split("//")[0]
        if depth == 0 and start is None:
            stripped = code.strip()
            if not stripped or stripped.startswith("#"):
                continue
            if re.match(r"^(namespace|extern)\b.*\{\s*$", stripped) or stripped.startswith("}  //") \
                    or stripped == "}":
                statement = []
                continue
            statement.append((i, code))
            text = " ".join(c for _, c in statement)
            if code.rstrip().endswith(";"):
                statement = []
                continue
            if "{" in code:
                first = statement[0][1]
                if "(" in text and not re.match(r"^(class|struct|enum|union)\b", first.strip()) \
                        and "=" not in text.split("(")[0]:
                    name = text.split("(")[0].split()[-1]
                    start = (name, statement[0][0] + 1)
                    depth = code.count("{") - code.count("}")
                    if depth == 0:  # one-line body
                        start = None
                else:
                    depth = code.count("{") - code.count("}")
                    if depth == 0:
                        statement = []
                        continue
                    start = ("(type)", statement[0][0] + 1)
                statement = []
                continue
            continue
        depth += code.count("{") - code.count("}")
        if depth <= 0 and start is not None:
            name, first = start
            if name != "(type)":
                yield name, first, i - first
            start = None
            depth = 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=15)
    parser.add_argument("dirs", nargs="*", default=["core", "server", "client", "proto"])
    args = parser.parse_args()
    rows = []
    for d in args.dirs:
        for path in sorted(pathlib.Path(d).rglob("*.cc")):
            if "/tests/" in str(path):
                continue
            for name, line, length in functions(path):
                rows.append((length, f"{path}:{line}", name))
    rows.sort(reverse=True)
    for length, where, name in rows[:args.top]:
        print(f"{length:5d}  {where:50s} {name}")
    print(f"functions over 80 lines: {sum(1 for r in rows if r[0] > 80)} of {len(rows)}")


if __name__ == "__main__":
    main()
