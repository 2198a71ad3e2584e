"""hil/with-arm64 without booting: its cache key, module order, environment, scripts.

Booting the board is tests/arm64/ (selected with ``-m arm64`` / ``-m arm64_smoke``).
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "hil" / "with-arm64"


def _load() -> ModuleType:
    loader = importlib.machinery.SourceFileLoader("hil_with_arm64", str(TOOL))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


wa = _load()


def test_image_key_changes_with_each_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    files = tmp_path / "arm64"
    shutil.copytree(ROOT / "hil" / "arm64", files)
    monkeypatch.setattr(wa, "FILES", files)
    base = wa.image_key()
    assert base == wa.image_key()  # deterministic
    keys = {base}
    for name in ("init", "setup", "hil-run.service"):
        path = files / name
        original = path.read_bytes()
        path.write_bytes(original + b"\n# changed\n")
        keys.add(wa.image_key())
        path.write_bytes(original)
    assert wa.image_key() == base
    monkeypatch.setattr(wa, "PACKAGES", (*wa.PACKAGES, "htop"))
    keys.add(wa.image_key())
    monkeypatch.undo()
    monkeypatch.setattr(wa, "FILES", files)
    monkeypatch.setenv("HIL_ARM64_MIRROR", "http://mirror.example/debian")
    keys.add(wa.image_key())
    # guest-run is copied in on every run: it is not an input of the image
    (files / "guest-run").write_text("changed\n")
    monkeypatch.delenv("HIL_ARM64_MIRROR")
    assert wa.image_key() == base
    assert len(keys) == 6  # base, three files, the package list, the mirror


def test_cache_dir_outside_the_checkout(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("HIL_ARM64_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert wa.cache_dir() == tmp_path / "hilbridge-arm64"
    monkeypatch.setenv("HIL_ARM64_CACHE", str(tmp_path / "c"))
    assert wa.cache_dir() == tmp_path / "c"


def _ko(depends: str) -> bytes:
    # the tail of a module's .modinfo section: NUL-separated key=value strings
    return b"\x7fELF...\0license=GPL\0depends=" + depends.encode() + b"\0name=x\0vermagic=6.1\0"


def test_modinfo_depends() -> None:
    assert wa.modinfo_depends(_ko("jbd2,mbcache,crc16")) == ["jbd2", "mbcache", "crc16"]
    assert wa.modinfo_depends(_ko("")) == []
    assert wa.modinfo_depends(_ko("virtio_pci_legacy_dev,virtio-ring")) == [
        "virtio_pci_legacy_dev",
        "virtio_ring",
    ]
    assert wa.modinfo_depends(b"no modinfo at all") == []


def test_initramfs_modules_dependencies_first(tmp_path: Path) -> None:
    kernel = tmp_path / "6.1.0-arm64" / "kernel"
    deps = {"ext4": "jbd2,mbcache,crc16", "jbd2": "", "mbcache": "", "crc16": "", "vcan": "can"}
    for name, dep in deps.items():
        (kernel / "fs").mkdir(parents=True, exist_ok=True)
        (kernel / "fs" / f"{name}.ko").write_bytes(_ko(dep))
    moddir = kernel.parent
    order = [p.stem for p in wa.initramfs_modules(moddir, ["ext4"], required=True)]
    assert order[-1] == "ext4" and sorted(order[:-1]) == ["crc16", "jbd2", "mbcache"]
    with pytest.raises(wa.Arm64Error, match="no module can"):
        wa.initramfs_modules(moddir, ["vcan"], required=True)
    assert [p.stem for p in wa.initramfs_modules(moddir, ["nope"], required=False)] == []


def test_guest_env_passes_what_means_the_same_in_the_guest(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("HIL_X", "1")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    monkeypatch.setenv("VIRTUAL_ENV", "/host/venv")  # a host path: x86 binaries
    monkeypatch.setenv("OTHER", "o")
    env = wa.guest_env(["OTHER", "NEW=v"])
    assert env["HIL_X"] == "1" and env["CAN_CHANNEL"] == "vcan0"
    assert env["OTHER"] == "o" and env["NEW"] == "v"
    assert "VIRTUAL_ENV" not in env
    assert env["PATH"] == wa.GUEST_PATH and env["HIL_ARM64_VM"] == "1"


def test_command_line_errors() -> None:
    for argv, needle in (([], "no command given"), (["--timeout", "0", "true"], "--timeout")):
        r = subprocess.run(
            [sys.executable, str(TOOL), *argv], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 2 and needle in r.stderr, r.stderr


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck not installed")
@pytest.mark.parametrize(
    ("script", "shell"), [("init", "sh"), ("setup", "sh"), ("guest-run", "bash")]
)
def test_shellcheck(script: str, shell: str) -> None:
    r = subprocess.run(
        ["shellcheck", f"--shell={shell}", str(ROOT / "hil" / "arm64" / script)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout + r.stderr
