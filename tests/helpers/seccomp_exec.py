"""Run a command under the system call filter a unit asks for, as systemd would set it up just
before it starts the service (tests/systemd/test_unit.py):

    python tests/helpers/seccomp_exec.py FILTER.json -- CMD ARG...

FILTER.json: ``{"allow": [names], "families": [AF_ numbers], "errno": N}``. Every system call not
in ``allow`` fails with errno N (SystemCallErrorNumber=), and ``socket()`` succeeds only for the
listed address families (RestrictAddressFamilies=). Uses libseccomp through ctypes; the caller
has set no_new_privs (setpriv --no-new-privs), which an unprivileged filter needs.
"""

import ctypes
import ctypes.util
import json
import os
import sys

SCMP_ACT_ALLOW = 0x7FFF0000
SCMP_CMP_EQ = 4


def scmp_act_errno(errno: int) -> int:
    return 0x00050000 | (errno & 0xFFFF)


class ArgCmp(ctypes.Structure):  # struct scmp_arg_cmp
    _fields_ = [("arg", ctypes.c_uint), ("op", ctypes.c_int),
                ("datum_a", ctypes.c_uint64), ("datum_b", ctypes.c_uint64)]


def load_filter(allow: list[str], families: list[int], errno: int) -> list[str]:
    """Load the filter into this process; returns the names this architecture does not have."""
    lib = ctypes.CDLL(ctypes.util.find_library("seccomp") or "libseccomp.so.2", use_errno=True)
    lib.seccomp_init.restype = ctypes.c_void_p
    lib.seccomp_init.argtypes = [ctypes.c_uint32]
    lib.seccomp_syscall_resolve_name.argtypes = [ctypes.c_char_p]
    lib.seccomp_rule_add_array.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_int,
                                           ctypes.c_uint, ctypes.POINTER(ArgCmp)]
    lib.seccomp_load.argtypes = [ctypes.c_void_p]
    ctx = lib.seccomp_init(scmp_act_errno(errno))
    if not ctx:
        raise OSError("seccomp_init failed")
    missing = []
    for name in sorted(set(allow)):
        nr = lib.seccomp_syscall_resolve_name(name.encode())
        if nr < 0:  # not a system call of this architecture
            missing.append(name)
            continue
        if name == "socket":
            for fam in families:
                cmp = ArgCmp(0, SCMP_CMP_EQ, fam, 0)
                rc = lib.seccomp_rule_add_array(ctx, SCMP_ACT_ALLOW, nr, 1, ctypes.byref(cmp))
                if rc < 0:
                    raise OSError(-rc, f"seccomp rule for socket({fam})")
            continue
        rc = lib.seccomp_rule_add_array(ctx, SCMP_ACT_ALLOW, nr, 0, None)
        if rc < 0:
            raise OSError(-rc, f"seccomp rule for {name}")
    rc = lib.seccomp_load(ctx)
    if rc < 0:
        raise OSError(-rc, "seccomp_load")
    return missing


def main() -> None:
    sep = sys.argv.index("--")
    spec = json.loads(open(sys.argv[1]).read())
    cmd = sys.argv[sep + 1:]
    load_filter(spec["allow"], spec["families"], spec["errno"])
    os.execvp(cmd[0], cmd)


if __name__ == "__main__":
    main()
