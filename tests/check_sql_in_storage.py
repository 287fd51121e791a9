#!/usr/bin/env python3
"""No SQL outside server/storage/: the store owns every statement.

Scans the string literals of server/**/*.{h,cc} outside server/storage/ for
SQL (SELECT, INSERT INTO, UPDATE … SET, DELETE FROM, SAVEPOINT, RELEASE,
ROLLBACK, BEGIN, COMMIT, CREATE TABLE/INDEX, PRAGMA, json_extract). Comments
are not scanned: prose may name a statement.

KNOWN lists the files that still hold SQL until it moves behind Store /
StoreReader methods (server/ARCHITECTURE.md); the check fails on SQL in any
other file, and on a KNOWN entry that no longer has any, so the list only
shrinks. It is empty: every statement is in server/storage/. Exit 0 when clean, 1 otherwise.
Python 3 standard library only.

Usage: tests/check_sql_in_storage.py [--source-dir DIR] [--list]
"""

import argparse
import os
import re
import sys

# Files outside storage that still run SQL of their own, and why.
KNOWN = set()

SQL_RE = re.compile(
    r"\b(SELECT\s|INSERT\s+INTO|UPDATE\s+\w+\s+SET|DELETE\s+FROM|SAVEPOINT|RELEASE\s|ROLLBACK|"
    r"BEGIN(\s+(IMMEDIATE|DEFERRED|EXCLUSIVE|TRANSACTION))?\s*;?$|COMMIT\s*;?$|"
    r"CREATE\s+(TABLE|INDEX|VIEW|TRIGGER)|PRAGMA\s|json_extract)")


def string_literals(text):
    """(line number, contents) of each ordinary string literal of C++ `text`,
    skipping // and /* */ comments and character literals."""
    out = []
    i, n, line = 0, len(text), 1
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            i += 1
        elif text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            line += text.count("\n", i, j)
            i = j
        elif c == "R" and text.startswith('R"', i) and (i == 0 or not text[i - 1].isalnum()):
            k = text.find("(", i + 2)
            delim = ")" + text[i + 2:k] + '"'
            j = text.find(delim, k)
            j = n if j < 0 else j
            out.append((line, text[k + 1:j]))
            line += text.count("\n", i, j)
            i = j + len(delim)
        elif c == '"':
            j, buf = i + 1, []
            while j < n and text[j] != '"' and text[j] != "\n":
                if text[j] == "\\" and j + 1 < n:
                    buf.append(text[j:j + 2])
                    j += 2
                else:
                    buf.append(text[j])
                    j += 1
            out.append((line, "".join(buf)))
            i = j + 1
        elif c == "'":
            j = i + 1
            while j < n and text[j] != "'" and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            i = j + 1
        else:
            i += 1
    return out


def sql_in(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    return [(ln, s) for ln, s in string_literals(text) if SQL_RE.search(s.strip())]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source-dir", default=os.path.join(os.path.dirname(__file__), ".."))
    ap.add_argument("--list", action="store_true", help="print every SQL literal found")
    args = ap.parse_args()
    root = os.path.abspath(args.source_dir)
    found = {}
    for dirpath, _, files in os.walk(os.path.join(root, "server")):
        for name in sorted(files):
            if not name.endswith((".h", ".cc")):
                continue
            rel = os.path.relpath(os.path.join(dirpath, name), root).replace(os.sep, "/")
            if rel.startswith("server/storage/"):
                continue
            hits = sql_in(os.path.join(root, rel))
            if hits:
                found[rel] = hits
    problems = 0
    for rel in sorted(found):
        if args.list or rel not in KNOWN:
            for ln, s in found[rel]:
                print(f"{rel}:{ln}: SQL outside server/storage/: \"{s.strip()[:80]}\"")
        if rel not in KNOWN:
            problems += 1
    for rel in sorted(KNOWN - set(found)):
        print(f"{rel}: no SQL any more: remove it from KNOWN in tests/check_sql_in_storage.py")
        problems += 1
    if problems:
        print(f"check_sql_in_storage: {problems} problem(s)")
        return 1
    known = ", ".join(sorted(KNOWN)) or "none"
    print(f"check_sql_in_storage: no SQL outside server/storage/ but the known files ({known})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
