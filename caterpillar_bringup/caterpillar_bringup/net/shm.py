"""Fast DDS's shared-memory files that nobody owns any more, found and removed.

Fast DDS's shared-memory transport keeps its files in /dev/shm:

    fastrtps_<16 hex>            a participant's data segment
    fastrtps_<16 hex>_el         its lock file, flock()ed while the participant lives
    fastrtps_port<N>             a port: the ring of buffer descriptors that readers on port N take
    fastrtps_port<N>_el, _sl     its lock files, flock()ed while a reader has the port open
    sem.fastrtps_port<N>_mutex   the port's named mutex (a POSIX semaphore), taken to open or make it

A process that is killed cannot remove its own: its lock files stay behind, unlocked. A
process that ends cleanly removes its lock files but leaves the port segment and its
mutex, to be opened again by the next participant on port N; a machine that runs on many
domains (a test suite picks a domain per test) gathers one per port it ever used.

`clean` removes what Fast DDS's own `fastdds shm clean` does (segments and ports whose lock
file nobody holds) and the ports that nobody holds open: a port is removed only while this
process holds the port's mutex (so no participant is opening it meanwhile), no lock file of
it exists, and no live participant maps it (the processes that hold a lock of Fast DDS, from
/proc/locks, and their /proc/PID/maps; when one of them cannot be read, such ports are kept). Files in use are never touched, so a run going on beside keeps
its own. Linux only; pure Python (ctypes for the semaphores).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import fcntl
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

SHM = Path("/dev/shm")
_SEGMENT_LOCK = re.compile(r"^fastrtps_[0-9a-z]{16}_(el|sl)$")
_PORT_LOCK = re.compile(r"^fastrtps_port(\d{1,5})_(el|sl)$")
_PORT = re.compile(r"^fastrtps_port(\d{1,5})$")
_SEM_FAILED = ctypes.c_void_p(-1).value


@dataclass
class Cleaned:
    """What `clean` removed (file names) and how many it kept because they are in use."""

    segments: list[str] = field(default_factory=list)  # data segments of participants that are gone
    ports: list[str] = field(default_factory=list)  # ports that no process holds open
    in_use: int = 0  # segments and ports kept: locked, mapped, or their mutex taken

    @property
    def removed(self) -> int:
        """How many files were removed, lock files and mutexes included."""
        return len(self.segments) + len(self.ports)

    def __str__(self) -> str:
        return f"{self.removed} files of Fast DDS no process uses removed from /dev/shm, {self.in_use} in use kept"


def locked(path: Path) -> bool:
    """Whether another process holds a flock() on `path` (False for a file that is gone)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases the lock taken here
    return False


def lock_holders(shm_dir: Path = SHM) -> dict[str, set[int]]:
    """The Fast DDS lock files in `shm_dir` that a process holds (/proc/locks), each with the processes
    that hold it."""
    names = {}
    for entry in os.scandir(shm_dir):
        if _SEGMENT_LOCK.match(entry.name) or _PORT_LOCK.match(entry.name):
            try:
                names[entry.inode()] = entry.name
            except FileNotFoundError:
                continue
    holders: dict[str, set[int]] = {}
    with open("/proc/locks", encoding="ascii", errors="replace") as f:
        for line in f:  # "1: FLOCK  ADVISORY  WRITE 3210 00:19:12345 0 EOF" (a waiter has "->" first)
            fields = line.split()
            at = next((k for k, v in enumerate(fields) if v in ("FLOCK", "POSIX", "OFDLCK")), None)
            if at is None or len(fields) < at + 5:
                continue
            pid, inode = fields[at + 3], fields[at + 4].rsplit(":", 1)[-1]
            if pid.isdigit() and inode.isdigit() and int(inode) in names:
                holders.setdefault(names[int(inode)], set()).add(int(pid))
    return holders


def participants(shm_dir: Path = SHM) -> set[int]:
    """The processes that hold a lock on a Fast DDS lock file in `shm_dir` (/proc/locks): every live
    participant holds its data segment's, so any process that maps a port of Fast DDS is one of them."""
    return set().union(*lock_holders(shm_dir).values())


def listened_ports(pid: int, shm_dir: Path = SHM) -> set[int]:
    """The shared-memory ports process `pid` listens on: those whose lock file it holds."""
    return {int(m.group(1)) for name, pids in lock_holders(shm_dir).items()
            if pid in pids and (m := _PORT_LOCK.match(name))}


def mapped_files(shm_dir: Path = SHM) -> set[str] | None:
    """The names of the files in `shm_dir` that a live Fast DDS participant maps (`participants`); None
    if one's maps could not be read (another user's, without privileges): then nobody can say that a
    file is unused."""
    prefix = str(shm_dir.resolve()) + "/"
    names: set[str] = set()
    for pid in participants(shm_dir):
        try:
            with open(f"/proc/{pid}/maps", encoding="utf-8", errors="replace") as f:
                for line in f:
                    at = line.find(prefix)
                    if at >= 0:
                        names.add(line[at + len(prefix):].rstrip("\n").removesuffix(" (deleted)"))
        except (FileNotFoundError, ProcessLookupError):  # it ended meanwhile
            continue
        except PermissionError:
            return None
    return names


def _remove(path: Path, out: list[str]) -> None:
    try:
        path.unlink()
        out.append(path.name)
    except FileNotFoundError:
        pass


class Semaphores:
    """The POSIX semaphores of glibc (sem_open and friends), for the ports' named mutexes."""

    def __init__(self) -> None:
        lib = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if not hasattr(lib, "sem_open"):  # glibc before 2.34 keeps them in librt
            lib = ctypes.CDLL(ctypes.util.find_library("rt"), use_errno=True)
        lib.sem_open.restype = ctypes.c_void_p
        lib.sem_open.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_uint, ctypes.c_uint]
        for name in ("sem_trywait", "sem_post", "sem_close"):
            getattr(lib, name).argtypes = [ctypes.c_void_p]
        lib.sem_unlink.argtypes = [ctypes.c_char_p]
        self.lib = lib

    def take(self, name: str):
        """Open (or make, unlocked) the semaphore `name` and take it without waiting: its handle, or None
        if somebody holds it."""
        handle = self.lib.sem_open(("/" + name).encode(), os.O_CREAT, 0o644, 1)
        if handle in (None, _SEM_FAILED):
            return None
        if self.lib.sem_trywait(handle) != 0:
            self.lib.sem_close(handle)
            return None
        return handle

    def give_back(self, handle, name: str, unlink: bool) -> None:
        """Release a semaphore taken by `take`; with `unlink`, remove its name too (as the port it guards is gone)."""
        if unlink:
            self.lib.sem_unlink(("/" + name).encode())
        self.lib.sem_post(handle)
        self.lib.sem_close(handle)


def clean(shm_dir: Path = SHM) -> Cleaned:
    """Remove the Fast DDS files in `shm_dir` that no process uses (the module docstring says which
    and how); return what was removed. Safe beside running participants: what they use is kept."""
    out = Cleaned()
    if not shm_dir.is_dir():
        return out
    names = set(os.listdir(shm_dir))
    for name in sorted(n for n in names if _SEGMENT_LOCK.match(n)):  # participants' data segments
        if locked(shm_dir / name):
            out.in_use += 1
            continue
        _remove(shm_dir / name[:-3], out.segments)
        _remove(shm_dir / name, out.segments)
    ports = {int(m.group(1)) for n in names if (m := _PORT.match(n) or _PORT_LOCK.match(n))}
    if not ports or shm_dir.resolve() != SHM.resolve():  # the mutexes live in /dev/shm, whatever shm_dir is
        return out
    # every candidate port's mutex is taken first (no participant opens one of them meanwhile), then
    # the processes' maps are read once, then the ports are judged and removed, then the mutexes given back
    sem = Semaphores()
    held: dict[int, object] = {}
    try:
        for port in sorted(ports):
            handle = sem.take(f"fastrtps_port{port}_mutex")
            if handle is None:  # a participant is opening the port right now (or died doing so: kept)
                out.in_use += 1
            else:
                held[port] = handle
        maps = mapped_files(shm_dir) if held else set()
        for port in list(held):
            base = f"fastrtps_port{port}"
            locks = [shm_dir / (base + s) for s in ("_el", "_sl") if (shm_dir / (base + s)).exists()]
            # open (a lock held), or closed cleanly but mapped by a process (a writer may hold it open)
            if any(locked(p) for p in locks) or (not locks and (maps is None or base in maps)):
                out.in_use += 1
                continue
            for p in locks:
                _remove(p, out.ports)
            _remove(shm_dir / base, out.ports)
            sem.give_back(held.pop(port), base + "_mutex", unlink=True)
            out.ports.append(f"sem.{base}_mutex")
    finally:
        for port, handle in held.items():
            sem.give_back(handle, f"fastrtps_port{port}_mutex", unlink=False)
    return out


def count(shm_dir: Path = SHM) -> int:
    """How many Fast DDS files `shm_dir` holds (segments, ports, their locks and mutexes)."""
    try:
        return sum(1 for n in os.listdir(shm_dir) if n.startswith(("fastrtps_", "sem.fastrtps_")))
    except FileNotFoundError:
        return 0


__all__ = ["Cleaned", "Semaphores", "clean", "count", "listened_ports", "lock_holders", "locked", "mapped_files",
           "participants", "SHM"]
