"""Build LIGGGHTS 3.8.0 from Debian's source package with sinterflow's contact model.

The engine is cached under $SINTERFLOW_HOME/engines/<key>/, where the key hashes the
Debian source checksum, sinterflow's C++ files, the source patches and the build flags.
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
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

from sinterflow.engine import patches
from sinterflow.errors import BuildError
from sinterflow.fileio import write_json
from sinterflow.paths import MODEL_SOURCES_DIR, sinterflow_home

PACKAGE = "liggghts"
BINARY_NAME = "lmp_sinterflow"
MAKE_TARGET = "serial"
BUILD_FLAGS = f"make -C src stubs; make -C src -j{{jobs}} {MAKE_TARGET} (Makefile.{MAKE_TARGET} defaults)"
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


def cache_key(source_sha256: str, jobs_independent_flags: str = BUILD_FLAGS) -> str:
    """The engine's hash: Debian source checksum, C++ files, patches and build flags."""
    digest = hashlib.sha256()
    digest.update(b"source\0" + source_sha256.encode() + b"\n")
    for path in model_files():
        digest.update(b"model\0" + path.name.encode() + b"\0" + path.read_bytes() + b"\n")
    digest.update(b"patches\0" + patches.fingerprint().encode() + b"\n")
    digest.update(b"flags\0" + jobs_independent_flags.encode() + b"\n")
    return digest.hexdigest()[:16]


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
    return Source(source, sha256_file(source))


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


def build_engine(source: Path | None = None, *, jobs: int | None = None, force: bool = False) -> dict:
    """Build (or find cached) the sintering LIGGGHTS binary; return its manifest."""
    home = sinterflow_home()
    home.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    resolved = resolve_source(source, home)
    key = cache_key(resolved.sha256)
    target = engine_dir(key, home)
    manifest_path = target / "engine.json"
    if manifest_path.is_file() and not force:
        manifest = json.loads(manifest_path.read_text())
        if Path(manifest["path"]).is_file():
            _write_current(home, manifest)
            log(f"engine {key} is up to date ({manifest['path']}); nothing to do")
            manifest["cached"] = True
            return manifest
    jobs = jobs or os.cpu_count() or 1
    for tool in ("make", "g++"):
        if shutil.which(tool) is None:
            raise BuildError(f"'{tool}' is not installed. Fix: `apt-get install g++ make`, then run "
                             "`sinterflow engine build` again.")
    target.mkdir(parents=True, exist_ok=True)
    build_log = target / "build.log"
    build_log.write_text(f"sinterflow engine build {key}\nsource {resolved.path} sha256 {resolved.sha256}\n")
    # The patched, compiled tree is kept per (source, patches): a change of sinterflow's own C++
    # then recompiles only what depends on it (about 20 s instead of minutes).
    tree_key = hashlib.sha256((resolved.sha256 + patches.fingerprint()).encode()).hexdigest()[:16]
    work = home / "build" / tree_key
    marker = work / ".sinterflow-tree"
    if marker.is_file() and not force:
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
    _invalidate_model_objects(src)
    log(f"compiling LIGGGHTS with the sintering model ({jobs} jobs; log: {build_log})")
    if not (src / "STUBS" / "libmpi_stubs.a").is_file():
        _run(["make", "stubs"], cwd=src, what="make stubs", log_file=build_log)
    _run(["make", f"-j{jobs}", MAKE_TARGET], cwd=src, what=f"make {MAKE_TARGET}", log_file=build_log)
    marker.write_text(str(tree) + "\n")
    built = src / f"lmp_{MAKE_TARGET}"
    if not built.is_file():
        raise BuildError(f"make finished but {built} is missing. Fix: read {build_log}.")
    binary = target / BINARY_NAME
    shutil.move(built, binary)  # the compiled tree stays for fast rebuilds; its binary moves to the cache
    manifest = {
        "path": str(binary),
        "hash": key,
        "liggghts_version": liggghts_version(tree),
        "debian_version": resolved.debian_version,
        "models": list(MODELS),
        "source": str(resolved.path),
        "source_sha256": resolved.sha256,
        "build_flags": BUILD_FLAGS.format(jobs=jobs),
        "build_log": str(build_log),
        "build_seconds": round(time.perf_counter() - started, 1),
        "licence": "LIGGGHTS and sinterflow's contact model: GPL-2.0-or-later",
    }
    write_json(manifest_path, manifest)
    _write_current(home, manifest)
    log(f"built engine {key} in {manifest['build_seconds']} s: {binary}")
    manifest["cached"] = False
    return manifest


def _invalidate_model_objects(src: Path) -> None:
    """Delete the objects that include sinterflow's model headers, so that make recompiles them.

    The make route's dependency files (.d) know existing headers but not a newly added model, so
    objects are also removed when their .d names a model-style header or when no .d exists yet.
    """
    obj_dir = src / f"Obj_{MAKE_TARGET}"
    if not obj_dir.is_dir():
        return
    names = [p.name for p in model_files()] + ["style_normal_model.h", "contact_models.h"]
    for dep in obj_dir.glob("*.d"):
        text = dep.read_text(errors="replace")
        if any(name in text for name in names):
            dep.with_suffix(".o").unlink(missing_ok=True)
    for stem in ("lammps", "contact_models", "pair_gran_proxy"):
        (obj_dir / f"{stem}.o").unlink(missing_ok=True)


def _write_current(home: Path, manifest: dict) -> None:
    """Remember the engine that the last build produced or confirmed."""
    record = {"hash": manifest["hash"], "source_sha256": manifest["source_sha256"], "path": manifest["path"]}
    write_json(home / "current.json", record)
