#!/usr/bin/env python3
"""The docs test (ctest `docs`): the commands in README.md and docs/*.md run.

    check_docs.py SOURCE_DIR BUILD_DIR [PYTHON_MODULE_DIR]

Marks, each on the line right before a fenced block's opening fence:
  <!-- runnable -->          the block (```sh, ```bash or ```python) runs and
                             must exit with status 0;
  <!-- same-as: PATH -->     the block equals the file PATH of the source tree
                             (e.g. an example program that a test compiles).
A file's runnable blocks run in order in one fresh temporary folder holding a
link to every top-level entry of the source tree and `build` -> BUILD_DIR, so
they read `build/ccvpe`, `tests/data/...` as written and write only there;
sh blocks under bash -euo pipefail, python blocks with PYTHON_MODULE_DIR on
PYTHONPATH (skipped without it). A failure names FILE:LINE of its block.
Standard library only.
"""
import os
import re
import subprocess
import sys
import tempfile
import textwrap

MARK = re.compile(r'^\s*<!--\s*(runnable|same-as:\s*(\S+))\s*-->\s*$')
FENCE = re.compile(r'^(\s*)(```+)\s*([\w+-]*)')
TIMEOUT_S = 120


def blocks(path):
    """(line of the opening fence, language, mark, same-as path, text) for every fenced block."""
    lines = open(path, encoding='utf-8').read().split('\n')
    for k, text in enumerate(lines):
        if MARK.match(text) and not (k + 1 < len(lines) and FENCE.match(lines[k + 1])):
            raise SystemExit('%s:%d: a mark not right before a fence' % (path, k + 1))
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, fence, lang = m.group(1), m.group(2), m.group(3)
        mark = MARK.match(lines[i - 1]) if i > 0 else None
        body = []
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            body.append(lines[j][len(indent):] if lines[j].startswith(indent) else lines[j].lstrip())
            j += 1
        if j == len(lines):
            raise SystemExit('%s:%d: a fence that is never closed' % (path, i + 1))
        yield (i + 1, lang, mark and mark.group(1).split(':')[0], mark and mark.group(2),
               textwrap.dedent('\n'.join(body)) + '\n')
        i = j + 1


def main():
    if len(sys.argv) not in (3, 4):
        raise SystemExit(__doc__)
    source, build = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    pymod = os.path.abspath(sys.argv[3]) if len(sys.argv) == 4 and sys.argv[3] else None
    docs = [os.path.join(source, 'README.md')] + sorted(
        os.path.join(source, 'docs', f) for f in os.listdir(os.path.join(source, 'docs')) if f.endswith('.md'))
    failures, ran, skipped = [], 0, 0
    for doc in docs:
        rel = os.path.relpath(doc, source)
        work = None
        for line, lang, mark, same_as, text in blocks(doc):
            where = '%s:%d' % (rel, line)
            if mark == 'same-as':
                want = open(os.path.join(source, same_as), encoding='utf-8').read()
                if text.rstrip('\n') != want.rstrip('\n'):
                    failures.append('%s: the block differs from %s' % (where, same_as))
                continue
            if mark != 'runnable':
                continue
            if lang not in ('sh', 'bash', 'python'):
                failures.append('%s: a runnable block must be sh, bash or python, not %r' % (where, lang))
                continue
            if lang == 'python' and not pymod:
                skipped += 1
                continue
            if work is None:
                work = tempfile.TemporaryDirectory(prefix='ccvpe-docs-')
                for entry in os.listdir(source):
                    if entry not in ('.git', 'build'):
                        os.symlink(os.path.join(source, entry), os.path.join(work.name, entry))
                os.symlink(build, os.path.join(work.name, 'build'))
            env = dict(os.environ, PYTHONDONTWRITEBYTECODE='1')
            if lang == 'python':
                env['PYTHONPATH'] = pymod + os.pathsep + env.get('PYTHONPATH', '')
                cmd = [sys.executable, '-']
            else:
                cmd = ['bash', '-euo', 'pipefail', '-s']
            print('-- %s (%s)' % (where, lang), flush=True)
            try:
                p = subprocess.run(cmd, input=text, cwd=work.name, env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, universal_newlines=True, timeout=TIMEOUT_S)
                rc, out = p.returncode, p.stdout
            except subprocess.TimeoutExpired as e:
                rc, out = 'timeout after %d s' % TIMEOUT_S, e.output or ''
                if isinstance(out, bytes):
                    out = out.decode('utf-8', 'replace')
            ran += 1
            if rc != 0:
                tail = '\n'.join(out.rstrip('\n').split('\n')[-20:])
                failures.append('%s: the block failed (exit %s):\n%s\n%s' % (
                    where, rc, textwrap.indent(text.rstrip('\n'), '    | '), textwrap.indent(tail, '    > ')))
        if work is not None:
            work.cleanup()
    for f in failures:
        print('FAILED ' + f, file=sys.stderr)
    print('%d blocks ran, %d python blocks skipped (no module), %d failures' % (ran, skipped, len(failures)))
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
