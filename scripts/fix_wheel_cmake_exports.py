#!/usr/bin/env python3
"""Point the ROS wheels' CMake export files at this machine's include dirs.

The ``ros-*`` wheels from PyPI were built in a manylinux container whose
Python lived in ``/opt/python/cp311-cp311``. Their CMake export files
(``<prefix>/share/<pkg>/cmake/*Export*.cmake``) still name that container's
Python and numpy include directories, and CMake refuses a target whose
INTERFACE_INCLUDE_DIRECTORIES do not exist. That breaks building any interface
package (``rosidl_generate_interfaces``) against the wheels.

This script rewrites those paths to the include directories of the Python that
runs it (run it with the venv's python) and of the numpy installed there. It
touches only files under ``sys.prefix`` (the venv), never system folders, and
is idempotent: a second run finds nothing to change.

Usage: .venv/bin/python scripts/fix_wheel_cmake_exports.py [-v]
"""
from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

# /opt/python/cp311-cp311/<rest>, up to the next ';' or '"' (CMake list/str end).
_FOREIGN = re.compile(r'/opt/python/cp3\d+-cp3\d+[^;"\s]*')


def _replacement(foreign: str) -> str:
    """Map one foreign include path to its counterpart on this machine."""
    if '/numpy/' in foreign:
        import numpy

        return numpy.get_include()
    if re.search(r'/include/python3\.\d+$', foreign):
        return sysconfig.get_paths()['include']
    raise SystemExit(f'fix_wheel_cmake_exports: do not know how to map {foreign!r}')


def main(argv: list[str]) -> int:
    verbose = '-v' in argv
    if sys.prefix == sys.base_prefix:
        raise SystemExit('fix_wheel_cmake_exports: run this with the venv python, not the system one')
    prefix = Path(sys.prefix)
    share = prefix / 'share'
    changed = 0
    for path in sorted(share.glob('*/cmake/*Export*.cmake')):
        text = path.read_text()
        if '/opt/python/' not in text:
            continue
        new = _FOREIGN.sub(lambda m: _replacement(m.group(0)), text)
        if new != text:
            path.write_text(new)
            changed += 1
            if verbose:
                print(f'fixed {path.relative_to(prefix)}')
    for inc in (sysconfig.get_paths()['include'],):
        if not Path(inc, 'Python.h').is_file():
            raise SystemExit(f'fix_wheel_cmake_exports: no Python.h in {inc}; install the Python headers')
    print(f'fix_wheel_cmake_exports: {changed} file(s) rewritten under {share}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
