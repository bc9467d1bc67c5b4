#!/usr/bin/env python3
"""check_engine_includes.py PROJECT_ROOT

What an engine takes (the runtime, the rig-file reader, the C API) may use
the C++ standard library only, OpenMP and SIMD intrinsics aside
(runtime/README.md, formats/README.md, ../shared/DESIGN.md). This reads
every #include of those files and fails, naming file and line, on:

- a system header that is not one of C++20's standard headers (nor the C
  headers a C99 API header needs, nor <omp.h>, <immintrin.h>, <cpuid.h>,
  <arm_neon.h>);
- a project header outside the engine's part (runtime/, the rig-file
  reader's files in formats/, bindings/c/).

A POSIX header (<unistd.h>, <fcntl.h>, <sys/...>) or a fitter header in any
of them makes it fail."""
import os
import re
import sys

# C++20's standard library headers ([headers], tables 24 and 25), less the
# C ones deprecated as <xxx.h> (their <cxxx> forms are here).
CXX_STANDARD = set("""
algorithm any array atomic barrier bit bitset charconv chrono codecvt compare complex concepts condition_variable
coroutine deque exception execution filesystem format forward_list fstream functional future initializer_list iomanip
ios iosfwd iostream istream iterator latch limits list locale map memory memory_resource mutex new numbers numeric
optional ostream queue random ranges ratio regex scoped_allocator semaphore set shared_mutex source_location span
sstream stack stdexcept stop_token streambuf string string_view strstream syncstream system_error thread tuple
type_traits typeindex typeinfo unordered_map unordered_set utility valarray variant vector version
cassert cctype cerrno cfenv cfloat cinttypes climits clocale cmath csetjmp csignal cstdarg cstddef cstdint cstdio
cstdlib cstring ctime cuchar cwchar cwctype
""".split())
C_FOR_C99_HEADER = {"stddef.h", "stdint.h"}  # the C API's header is C99
PLATFORM = {"omp.h", "immintrin.h", "cpuid.h", "arm_neon.h"}  # OpenMP and SIMD intrinsics

# The engine's files, and the project headers they may include.
ENGINE_FORMATS = ("rig_file", "crc32", "file_read")


def engine_files(root):
    out = []
    for folder in ("runtime", os.path.join("bindings", "c")):
        for base, _, names in os.walk(os.path.join(root, folder)):
            out += [os.path.join(base, n) for n in names if n.endswith((".h", ".cpp", ".c"))]
    out += [os.path.join(root, "formats", n + ext) for n in ENGINE_FORMATS for ext in (".h", ".cpp")
            if os.path.exists(os.path.join(root, "formats", n + ext))]
    return sorted(out)


def project_header_allowed(name, including, root, engine):
    """A quoted include must be one of the engine's own files, found as the
    compiler finds it: beside the including file, else from the project root
    (the tree's spelling), else under include/ (the C API's installed
    spelling, <skinffd/...>)."""
    tree_spelling = name[len("skinffd/"):] if name.startswith("skinffd/") else name  # installed -> tree
    for base, spelled in ((os.path.dirname(including), name), (root, name), (root, tree_spelling),
                          (os.path.join(root, "bindings", "c", "include"), name)):
        path = os.path.normpath(os.path.join(base, spelled))
        if os.path.exists(path):
            return path in engine
    return False


INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]')


def main(argv):
    if len(argv) != 2:
        print(__doc__)
        return 2
    root = os.path.abspath(argv[1])
    failures, checked = [], 0
    engine = set(engine_files(root))
    for path in engine_files(root):
        with open(path, encoding="utf-8") as f:
            for number, line in enumerate(f, 1):
                m = INCLUDE.match(line)
                if not m:
                    continue
                checked += 1
                kind, name = m.groups()
                where = "%s:%d: #include %s%s%s" % (os.path.relpath(path, root), number, kind, name,
                                                    ">" if kind == "<" else '"')
                if kind == "<" and name.startswith("skinffd/"):
                    ok = project_header_allowed(name, path, root, engine)
                elif kind == "<":
                    ok = name in CXX_STANDARD or name in C_FOR_C99_HEADER or name in PLATFORM
                else:
                    ok = project_header_allowed(name, path, root, engine)
                if not ok:
                    failures.append(where)
    files = len(engine_files(root))
    if checked == 0 or files < 10:
        print("found %d includes in %d files: the file list is wrong" % (checked, files))
        return 1
    for f in failures:
        print("not the standard library, OpenMP or intrinsics, nor the engine's own: " + f)
    print("%d includes in %d engine files checked, %d outside what an engine may take" % (checked, files, len(failures)))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
