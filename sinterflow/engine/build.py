"""Build LIGGGHTS 3.8.0 from Debian's source package with sinterflow's contact model.

The engine is cached under $SINTERFLOW_HOME/engines/<key>/, where the key hashes the
Debian source checksum, sinterflow's C++ files, the source patches and the build flags.
Two variants exist: the serial binary (the default, LIGGGHTS' Makefile.serial with its MPI
stubs) and, with `--mpi`, a binary linked against the machine's OpenMPI (Makefile.mpi without
VTK); the MPI variant's key also covers the MPI implementation and version.
The system's apt configuration is never touched: deb-src entries are derived from the
configured deb entries into a private apt state under the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from sinterflow.engine import patches
from sinterflow.errors import BuildError
from sinterflow.fileio import write_json
from sinterflow.paths import MODEL_SOURCES_DIR, sinterflow_home

PACKAGE = "liggghts"
BINARY_NAME = "lmp_sinterflow"
MAKE_TARGET = "serial"
BUILD_FLAGS = f"make -C src stubs; make -C src -j{{jobs}} {MAKE_TARGET} (Makefile.{MAKE_TARGET} defaults)"
MPI_BINARY_NAME = "lmp_sinterflow_mpi"
MPI_MAKE_TARGET = "mpi"
# Makefile.mpi of LIGGGHTS 3.8.0 asks for VTK 6.2 (-DLAMMPS_VTK and its libraries): sinterflow needs
# no VTK output, so those settings are emptied on make's command line; everything else is Makefile.mpi's.
MPI_MAKE_VARIABLES = ("CC=mpicxx", "LINK=mpicxx", "LMP_INC=-DLAMMPS_GZIP", "VTK_INC=", "VTK_PATH=", "VTK_LIB=")
MPI_BUILD_FLAGS = (f"make -C src -j{{jobs}} {MPI_MAKE_TARGET} {' '.join(MPI_MAKE_VARIABLES)} "
                   f"(Makefile.{MPI_MAKE_TARGET} defaults otherwise)")
MPI_PACKAGES = "libopenmpi-dev openmpi-bin"
MODELS = ("sintering",)
APT_SOURCES_DIR = Path("/etc/apt/sources.list.d")
APT_SOURCES_LIST = Path("/etc/apt/sources.list")


@dataclass(frozen=True)
class Source:
    """An obtained LIGGGHTS source: a tarball or an unpacked tree, and its checksum."""

    path: Path
    sha256: str
    debian_version: str | None = None


def log(message: str) -> None:
    """Progress on stderr."""
    print(f"[sinterflow engine] {message}", file=sys.stderr, flush=True)


def sha256_file(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_tree(root: Path) -> str:
    """SHA-256 over the relative paths and contents of every file under a source tree's src/."""
    digest = hashlib.sha256()
    base = root / "src" if (root / "src").is_dir() else root
    for path in sorted(p for p in base.rglob("*") if p.is_file()):
        rel = path.relative_to(base).as_posix()
        if rel.startswith("Obj_") or rel.startswith("lmp_") or rel.endswith((".o", ".d", ".a")):
            continue
        digest.update(rel.encode() + b"\0" + sha256_file(path).encode() + b"\n")
    return digest.hexdigest()


def model_files() -> list[Path]:
    """sinterflow's C++ files that are compiled into LIGGGHTS."""
    return sorted(MODEL_SOURCES_DIR.glob("*.h")) + sorted(MODEL_SOURCES_DIR.glob("*.cpp"))


def _law_digest(source_sha256: str):
    """SHA-256 state over what defines the contact law: Debian source checksum, C++ files, patches."""
    digest = hashlib.sha256()
    digest.update(b"source\0" + source_sha256.encode() + b"\n")
    for path in model_files():
        digest.update(b"model\0" + path.name.encode() + b"\0" + path.read_bytes() + b"\n")
    digest.update(b"patches\0" + patches.fingerprint().encode() + b"\n")
    return digest


def cache_key(source_sha256: str, jobs_independent_flags: str = BUILD_FLAGS) -> str:
    """The engine's hash: Debian source checksum, C++ files, patches and build flags."""
    digest = _law_digest(source_sha256)
    digest.update(b"flags\0" + jobs_independent_flags.encode() + b"\n")
    return digest.hexdigest()[:16]


def model_key(source_sha256: str) -> str:
    """The contact law's identity: cache_key without the build flags (equal for the serial and the MPI build)."""
    return _law_digest(source_sha256).hexdigest()[:16]


@dataclass(frozen=True)
class Variant:
    """One kind of engine binary: its make target, binary name, flags and 'current' record."""

    name: str
    make_target: str
    binary_name: str
    flags: str
    current_file: str
    mpi: bool


SERIAL = Variant("serial", MAKE_TARGET, BINARY_NAME, BUILD_FLAGS, "current.json", False)


def mpi_identity() -> str:
    """'Open MPI 4.1.4' (implementation and version of the machine's mpicxx/mpirun); raises BuildError if absent."""
    return _mpi_identity(shutil.which("mpicxx") or "", shutil.which("mpirun") or "")


@lru_cache(maxsize=4)
def _mpi_identity(mpicxx: str, mpirun: str) -> str:
    missing = [name for name, path in (("mpicxx", mpicxx), ("mpirun", mpirun)) if not path]
    if missing:
        verb = "is" if len(missing) == 1 else "are"
        raise BuildError(f"The MPI engine needs OpenMPI, but {' and '.join(missing)} {verb} not installed "
                         "on this machine. "
                         f"Fix: `apt-get install {MPI_PACKAGES}` (as root; `make engine` does it), then run "
                         "`sinterflow engine build --mpi` again; the serial engine works without it.")
    try:
        out = subprocess.run([mpirun, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"{mpirun} --version could not be run ({exc}). Fix: reinstall OpenMPI "
                         f"(`apt-get install --reinstall {MPI_PACKAGES}`).") from exc
    match = re.search(r"\(Open MPI\)\s*([0-9][0-9.]*)", out)
    if not match:
        first = out.strip().splitlines()[0] if out.strip() else "nothing"
        raise BuildError(f"{mpirun} is not OpenMPI's (its --version says {first!r}); sinterflow's MPI engine is "
                         f"built and launched with OpenMPI. Fix: `apt-get install {MPI_PACKAGES}` and put its "
                         "mpirun and mpicxx first on PATH.")
    return f"Open MPI {match.group(1)}"


def variant(mpi: bool = False) -> Variant:
    """The serial variant, or the MPI one (its flags name the installed MPI; BuildError if there is none)."""
    if not mpi:
        return SERIAL
    return Variant("mpi", MPI_MAKE_TARGET, MPI_BINARY_NAME, f"{MPI_BUILD_FLAGS} with {mpi_identity()}",
                   "current-mpi.json", True)


# ----------------------------------------------------------------------------- apt


def _deb_src_entries() -> tuple[str, str]:
    """deb822 deb-src stanzas derived from the configured deb entries."""
    stanzas = []
    for path in sorted(APT_SOURCES_DIR.glob("*.sources")):
        for block in re.split(r"\n\s*\n", path.read_text()):
            lines = [ln for ln in block.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
            fields = {}
            for ln in lines:
                if ":" in ln and not ln.startswith((" ", "\t")):
                    key, _, value = ln.partition(":")
                    fields[key.strip().lower()] = value.strip()
            if "deb" not in fields.get("types", "").split() or fields.get("enabled", "yes").lower() == "no":
                continue
            out = [ln if not ln.lower().startswith("types:") else "Types: deb-src" for ln in lines]
            stanzas.append("\n".join(out))
    one_line = []
    for path in [APT_SOURCES_LIST, *sorted(APT_SOURCES_DIR.glob("*.list"))]:
        if not path.is_file():
            continue
        for ln in path.read_text().splitlines():
            ln = ln.strip()
            if ln.startswith("deb ") or ln.startswith("deb\t"):
                one_line.append("deb-src" + ln[3:])
    text = "\n\n".join(stanzas)
    return text, "\n".join(one_line)


def download_debian_source(home: Path) -> Source:
    """Fetch Debian's liggghts source package into the cache with a private apt state."""
    src_cache = home / "sources"
    cached = _cached_debian_source(src_cache)
    if cached is not None:
        log(f"using the Debian source already in {src_cache}")
        return cached
    apt_dir = home / "apt"
    for sub in ("lists/partial", "cache/archives/partial", "sources.list.d"):
        (apt_dir / sub).mkdir(parents=True, exist_ok=True)
    deb822, one_line = _deb_src_entries()
    if not deb822 and not one_line:
        raise BuildError(
            f"No 'deb' entries found in {APT_SOURCES_DIR} or {APT_SOURCES_LIST} to derive deb-src entries from. "
            "Fix: download Debian's liggghts 3.8.0 source package yourself and pass it with "
            "`sinterflow engine build --source PATH`."
        )
    (apt_dir / "sources.list.d" / "sinterflow.sources").write_text(deb822 + "\n")
    (apt_dir / "sources.list").write_text(one_line + "\n")
    if shutil.which("apt-get") is None:
        raise BuildError("apt-get is not available. Fix: pass an already downloaded source with --source PATH.")
    options = [
        "-o", f"Dir::Etc::SourceList={apt_dir / 'sources.list'}",
        "-o", f"Dir::Etc::SourceParts={apt_dir / 'sources.list.d'}",
        "-o", f"Dir::State::Lists={apt_dir / 'lists'}",
        "-o", f"Dir::Cache={apt_dir / 'cache'}",
        "-o", "APT::Sandbox::User=root" if os.geteuid() == 0 else "Debug::NoLocking=1",
    ]
    log("updating a private apt index of deb-src entries (the system's apt configuration is untouched)")
    _run(["apt-get", *options, "-q", "update"], cwd=apt_dir, what="apt-get update")
    src_cache.mkdir(parents=True, exist_ok=True)
    log("downloading Debian's liggghts source package")
    # The Debian packaging tarball may be missing on the mirror (404); apt then exits non-zero
    # after downloading the .dsc and the orig tarball, which are all sinterflow needs.
    subprocess.run(["apt-get", *options, "-q", "source", "--download-only", PACKAGE],
                   cwd=src_cache, check=False)
    found = _cached_debian_source(src_cache)
    if found is None:
        raise BuildError(
            f"apt-get source {PACKAGE} did not leave a .dsc and a verified orig tarball in {src_cache}. "
            "Fix: check the machine's package sources (`apt-get update`), or download the source package "
            "and pass it with `sinterflow engine build --source PATH`."
        )
    return found


def _cached_debian_source(src_cache: Path) -> Source | None:
    """The verified orig tarball named by a .dsc in src_cache, or None."""
    for dsc in sorted(src_cache.glob(f"{PACKAGE}_*.dsc"), reverse=True):
        text = dsc.read_text(errors="replace")
        version = re.search(r"^Version:\s*(\S+)", text, re.M)
        block = re.search(r"^Checksums-Sha256:\s*\n((?:[ \t].*\n?)+)", text, re.M)
        if not block:
            continue
        for line in block.group(1).splitlines():
            parts = line.split()
            if len(parts) == 3 and ".orig.tar." in parts[2]:
                tarball = src_cache / parts[2]
                if tarball.is_file():
                    actual = sha256_file(tarball)
                    if actual != parts[0]:
                        tarball.unlink()
                        raise BuildError(
                            f"{tarball} has sha256 {actual}, but {dsc} lists {parts[0]}; the corrupt file was "
                            "removed. Fix: run `sinterflow engine build` again to download it afresh."
                        )
                    return Source(tarball, actual, version.group(1) if version else None)
    return None


def resolve_source(source: Path | None, home: Path) -> Source:
    """The LIGGGHTS source to build: --source (tarball or tree) or Debian's source package."""
    if source is None:
        return download_debian_source(home)
    source = source.expanduser().resolve()
    if not source.exists():
        raise BuildError(f"--source {source} does not exist. Fix: give the path of Debian's liggghts orig "
                         "tarball (liggghts_3.8.0+repack1.orig.tar.xz) or of an unpacked LIGGGHTS tree.")
    if source.is_dir():
        if not (source / "src" / "lammps.cpp").is_file():
            raise BuildError(f"--source {source} is a directory without src/lammps.cpp. Fix: point it at the "
                             "top of an unpacked LIGGGHTS 3.8.0 tree.")
        return Source(source, sha256_tree(source))
    import tarfile  # here, not at the top: a run that finds its cached engine never reads a tarball

    if not tarfile.is_tarfile(source):
        raise BuildError(f"--source {source} is neither a tar archive nor a directory. Fix: give the path of "
                         "Debian's liggghts orig tarball (liggghts_3.8.0+repack1.orig.tar.xz) or of an unpacked "
                         "LIGGGHTS tree.")
    actual = sha256_file(source)
    listed, dsc = _dsc_checksum(source)
    if listed is not None and listed != actual:
        raise BuildError(f"--source {source} has sha256 {actual}, but {dsc} beside it lists {listed}: the "
                         "tarball is corrupt or not the one the .dsc describes. Nothing was built or changed. "
                         "Fix: download the source package again (`apt-get source --download-only liggghts`) "
                         "or run `sinterflow engine build` without --source.")
    return Source(source, actual, _dsc_version(dsc) if dsc else None)


def _dsc_checksum(tarball: Path) -> tuple[str | None, Path | None]:
    """The sha256 that a Debian .dsc in the tarball's directory lists for it, and that .dsc (or None, None)."""
    for dsc in sorted(tarball.parent.glob("*.dsc")):
        text = dsc.read_text(errors="replace")
        block = re.search(r"^Checksums-Sha256:\s*\n((?:[ \t].*\n?)+)", text, re.M)
        for line in block.group(1).splitlines() if block else []:
            parts = line.split()
            if len(parts) == 3 and parts[2] == tarball.name:
                return parts[0].lower(), dsc
    return None, None


def _dsc_version(dsc: Path) -> str | None:
    """The Version: field of a .dsc."""
    match = re.search(r"^Version:\s*(\S+)", dsc.read_text(errors="replace"), re.M)
    return match.group(1) if match else None


def check_source_tree(source: Source) -> None:
    """Raise BuildError unless a tarball holds exactly one LIGGGHTS tree (top/src/lammps.cpp) and reads to its end."""
    if source.path.is_dir():
        return
    import tarfile

    try:
        with tarfile.open(source.path) as archive:
            names = archive.getnames()  # reads the whole archive: a truncated or corrupt one fails here
    except (tarfile.TarError, EOFError, OSError, ValueError) as exc:
        raise BuildError(f"--source {source.path} cannot be read as a tar archive ({type(exc).__name__}: {exc}). "
                         "Nothing was built or changed. Fix: download Debian's liggghts orig tarball again, or "
                         "run `sinterflow engine build` without --source.") from None
    names = [name.removeprefix("./") for name in names]
    tops = {name.split("/")[0] for name in names if name.endswith("/src/lammps.cpp") and name.count("/") == 2}
    if len(tops) != 1:
        raise BuildError(f"{source.path} does not unpack to one LIGGGHTS tree with src/lammps.cpp (found "
                         f"{len(tops)}). Nothing was built or changed. Fix: pass Debian's liggghts 3.8.0 orig "
                         "tarball.")


# ----------------------------------------------------------------------------- build


def _run(cmd: list[str], *, cwd: Path, what: str, log_file: Path | None = None) -> None:
    """Run a build step; on failure raise BuildError with the log's last lines."""
    if log_file is None:
        result = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
        if result.returncode != 0:
            tail = "\n".join((result.stdout + result.stderr).strip().splitlines()[-15:])
            raise BuildError(f"{what} failed (exit {result.returncode}):\n{tail}\nFix: check the machine's "
                             "package sources, or pass a downloaded source with --source PATH.")
        return
    with open(log_file, "a") as handle:
        handle.write(f"\n$ {' '.join(cmd)}  (in {cwd})\n")
        handle.flush()
        result = subprocess.run(cmd, cwd=cwd, stdout=handle, stderr=subprocess.STDOUT)
    if result.returncode != 0:
        tail = "\n".join(log_file.read_text(errors="replace").splitlines()[-25:])
        raise BuildError(f"{what} failed (exit {result.returncode}). Last lines of {log_file}:\n{tail}\n"
                         "Fix: make sure g++ and make are installed (`apt-get install g++ make`); the full log "
                         f"is kept in {log_file}.")


def _unpack(source: Source, work: Path) -> Path:
    """Unpack (or copy) the source into work/ and return the tree's top directory."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    if source.path.is_dir():
        tree = work / source.path.name
        shutil.copytree(source.path, tree, ignore=shutil.ignore_patterns("Obj_*", "lmp_*", "*.o"))
        return tree
    import tarfile

    with tarfile.open(source.path) as archive:
        archive.extractall(work, filter="data")
    tops = [p for p in work.iterdir() if (p / "src" / "lammps.cpp").is_file()]
    if len(tops) != 1:
        raise BuildError(f"{source.path} does not unpack to one LIGGGHTS tree with src/lammps.cpp. Fix: pass "
                         "Debian's liggghts 3.8.0 orig tarball.")
    return tops[0]


def liggghts_version(tree: Path) -> str:
    """The version in src/version_liggghts.txt, e.g. '3.8.0'."""
    path = tree / "src" / "version_liggghts.txt"
    return path.read_text(errors="replace").strip() if path.is_file() else "unknown"


def engine_dir(key: str, home: Path | None = None) -> Path:
    """Where the engine with this key lives."""
    return (home or sinterflow_home()) / "engines" / key


def build_engine(source: Path | None = None, *, jobs: int | None = None, force: bool = False,
                 mpi: bool = False) -> dict:
    """Build (or find cached) the sintering LIGGGHTS binary, serial or (mpi=True) OpenMPI; return its manifest."""
    kind = variant(mpi)  # with mpi: a missing OpenMPI is reported before anything is downloaded or written
    home = sinterflow_home()
    home.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    resolved = resolve_source(source, home)
    key = cache_key(resolved.sha256, kind.flags)
    target = engine_dir(key, home)
    manifest_path = target / "engine.json"
    if manifest_path.is_file() and not force:
        manifest = json.loads(manifest_path.read_text())
        if Path(manifest["path"]).is_file():
            _write_current(home, manifest, kind)
            log(f"{kind.name} engine {key} is up to date ({manifest['path']}); nothing to do")
            manifest["cached"] = True
            return manifest
    jobs = jobs or os.cpu_count() or 1
    for tool in ("make", "g++"):
        if shutil.which(tool) is None:
            raise BuildError(f"'{tool}' is not installed. Fix: `apt-get install g++ make`, then run "
                             "`sinterflow engine build` again.")
    # the patched, compiled tree is kept per (source, patches) and shared by both variants
    tree_key = hashlib.sha256((resolved.sha256 + patches.fingerprint()).encode()).hexdigest()[:16]
    work = home / "build" / tree_key
    marker = work / ".sinterflow-tree"
    reuse_tree = marker.is_file() and not force
    if not reuse_tree:
        check_source_tree(resolved)  # a junk tarball is refused before any cache entry exists
    target.mkdir(parents=True, exist_ok=True)
    build_log = target / "build.log"
    build_log.write_text(f"sinterflow engine build {key}\nsource {resolved.path} sha256 {resolved.sha256}\n")
    # The patched, compiled tree is kept per (source, patches): a change of sinterflow's own C++
    # then recompiles only what depends on it (about 20 s instead of minutes).
    if reuse_tree:
        tree = Path(marker.read_text().strip())
        log(f"reusing the compiled LIGGGHTS tree {tree}")
        src = tree / "src"
    else:
        log(f"unpacking {resolved.path.name}")
        tree = _unpack(resolved, work)
        src = tree / "src"
        patches.apply_patches(src)
    for path in model_files():
        shutil.copy2(path, src / path.name)
    patches.write_whitelist(src)
    _invalidate_model_objects(src, kind.make_target)
    log(f"compiling LIGGGHTS ({kind.name}) with the sintering model ({jobs} jobs; log: {build_log})")
    if kind.mpi:
        _run(["make", f"-j{jobs}", kind.make_target, *MPI_MAKE_VARIABLES], cwd=src, what=f"make {kind.make_target}",
             log_file=build_log)
    else:
        if not (src / "STUBS" / "libmpi_stubs.a").is_file():
            _run(["make", "stubs"], cwd=src, what="make stubs", log_file=build_log)
        _run(["make", f"-j{jobs}", kind.make_target], cwd=src, what=f"make {kind.make_target}", log_file=build_log)
    marker.write_text(str(tree) + "\n")
    built = src / f"lmp_{kind.make_target}"
    if not built.is_file():
        raise BuildError(f"make finished but {built} is missing. Fix: read {build_log}.")
    binary = target / kind.binary_name
    shutil.move(built, binary)  # the compiled tree stays for fast rebuilds; its binary moves to the cache
    manifest = {
        "path": str(binary),
        "hash": key,
        "liggghts_version": liggghts_version(tree),
        "debian_version": resolved.debian_version,
        "models": list(MODELS),
        "source": str(resolved.path),
        "source_sha256": resolved.sha256,
        "build_flags": kind.flags.format(jobs=jobs),
        "variant": kind.name,
        "mpi": kind.mpi,
        "mpi_implementation": mpi_identity() if kind.mpi else None,
        "build_log": str(build_log),
        "build_seconds": round(time.perf_counter() - started, 1),
        "licence": "LIGGGHTS and sinterflow's contact model: GPL-2.0-or-later",
    }
    write_json(manifest_path, manifest)
    _write_current(home, manifest, kind)
    log(f"built {kind.name} engine {key} in {manifest['build_seconds']} s: {binary}")
    manifest["cached"] = False
    return manifest


def _invalidate_model_objects(src: Path, make_target: str = MAKE_TARGET) -> None:
    """Delete the objects that include sinterflow's model headers, so that make recompiles them.

    The make route's dependency files (.d) know existing headers but not a newly added model, so
    objects are also removed when their .d names a model-style header or when no .d exists yet.
    """
    obj_dir = src / f"Obj_{make_target}"
    if not obj_dir.is_dir():
        return
    names = [p.name for p in model_files()] + ["style_normal_model.h", "contact_models.h"]
    for dep in obj_dir.glob("*.d"):
        text = dep.read_text(errors="replace")
        if any(name in text for name in names):
            dep.with_suffix(".o").unlink(missing_ok=True)
    for stem in ("lammps", "contact_models", "pair_gran_proxy"):
        (obj_dir / f"{stem}.o").unlink(missing_ok=True)


def _write_current(home: Path, manifest: dict, kind: Variant = SERIAL) -> None:
    """Remember the engine of this variant that the last build produced or confirmed."""
    record = {"hash": manifest["hash"], "source_sha256": manifest["source_sha256"], "path": manifest["path"]}
    write_json(home / kind.current_file, record)
