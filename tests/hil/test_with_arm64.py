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


PACKAGES_INDEX = """\
Package: linux-image-arm64
Source: linux-signed-arm64 (6.1.158+1)
Version: 6.1.158-1
Depends: linux-image-6.1.0-41-arm64 (= 6.1.158-1)
Description: Linux for 64-bit ARMv8 machines (meta-package)
 This package depends on the latest Linux kernel
 Filename: pool/not/a/field.deb
Filename: pool/main/l/linux-signed-arm64/linux-image-arm64_6.1.158-1_arm64.deb
SHA256: 00

Package: linux-image-6.1.0-41-arm64
Version: 6.1.158-1
Depends: kmod, linux-base (>= 4.3~), initramfs-tools (>= 0.120+deb8u2) | linux-initramfs-tool
Filename: pool/main/l/linux-signed-arm64/linux-image-6.1.0-41-arm64_6.1.158-1_arm64.deb
SHA256: {sha}

Package: busybox-static
Version: 1:1.35.0-4+b3
Filename: pool/main/b/busybox/busybox-static_1.35.0-4+b3_arm64.deb
SHA256: 11
"""


def _index(root: Path, sha: str = "ab") -> None:
    lists = root / "var/lib/apt/lists"
    lists.mkdir(parents=True)
    name = "deb.debian.org_debian_dists_bookworm_main_binary-arm64_Packages"
    (lists / name).write_text(PACKAGES_INDEX.format(sha=sha))


def test_kernel_and_busybox_come_from_the_first_stages_index(tmp_path: Path) -> None:
    _index(tmp_path)
    index = wa.packages_index(tmp_path)
    assert set(index) == {"linux-image-arm64", "linux-image-6.1.0-41-arm64", "busybox-static"}
    # a description's continuation line is not a field
    assert index["linux-image-arm64"]["Filename"].endswith("linux-image-arm64_6.1.158-1_arm64.deb")
    assert wa.kernel_package(index) == "linux-image-6.1.0-41-arm64"
    # neither is installed in the image: only downloaded on the host
    assert wa.KERNEL_PACKAGE not in wa.PACKAGES and wa.BUSYBOX_PACKAGE not in wa.PACKAGES
    del index["linux-image-6.1.0-41-arm64"]
    with pytest.raises(wa.Arm64Error, match="kernel package"):
        wa.kernel_package(index)
    with pytest.raises(wa.Arm64Error, match="Packages index"):
        wa.packages_index(tmp_path / "nothing")


def test_download_checks_the_sha256_of_the_index(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hashlib

    deb = tmp_path / "mirror/pool/main/l/linux-signed-arm64"
    deb.mkdir(parents=True)
    body = b"!<arch>\n a kernel package"
    (deb / "linux-image-6.1.0-41-arm64_6.1.158-1_arm64.deb").write_bytes(body)
    monkeypatch.setenv("HIL_ARM64_MIRROR", (tmp_path / "mirror").as_uri())
    for sha, ok in ((hashlib.sha256(body).hexdigest(), True), ("00" * 32, False)):
        root = tmp_path / f"root-{ok}"
        _index(root, sha)
        index = wa.packages_index(root)
        if ok:
            out = wa.download_deb(index, "linux-image-6.1.0-41-arm64", tmp_path / "d", root / "l")
            assert out.read_bytes() == body
        else:
            with pytest.raises(wa.Arm64Error, match="SHA256 mismatch"):
                wa.download_deb(index, "linux-image-6.1.0-41-arm64", tmp_path / "e", root / "l")
    with pytest.raises(wa.Arm64Error, match="no package"):
        wa.download_deb(index, "htop", tmp_path / "f", root / "l")
    with pytest.raises(wa.Arm64Error, match="cannot download"):
        wa.download_deb(index, "busybox-static", tmp_path / "g", root / "l")


def test_masked_units_are_unit_names() -> None:
    suffixes = (".service", ".mount", ".automount", ".socket", ".timer")
    assert all(u.endswith(suffixes) and " " not in u for u in wa.MASKED_UNITS)
    # what the guide and the tests need stays: udev (device units), journald, tmpfiles
    kept = {"systemd-udevd.service", "systemd-journald.service", "systemd-tmpfiles-setup.service"}
    assert not kept & set(wa.MASKED_UNITS)


def test_trim_index_keeps_the_downloaded_packages(tmp_path: Path) -> None:
    _index(tmp_path)
    (tmp_path / "debootstrap").mkdir()
    debpaths = tmp_path / "debootstrap/debpaths"
    debpaths.write_text("busybox-static /var/cache/apt/archives/busybox-static_1_arm64.deb\n")
    assert wa.trim_index(tmp_path) == 1
    index = wa.packages_index(tmp_path)
    assert list(index) == ["busybox-static"]
    assert index["busybox-static"]["SHA256"] == "11"
    debpaths.write_text(debpaths.read_text() + "htop /var/cache/apt/archives/htop_3_arm64.deb\n")
    with pytest.raises(wa.Arm64Error, match="htop"):
        wa.trim_index(tmp_path)


def test_stage2_forced_host_fails_with_the_reason_where_binfmt_is_unusable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(wa, "QEMU_USER", tmp_path / "no-qemu-user")
    for mode, expected in (("auto", "vm"), ("vm", "vm")):
        monkeypatch.setenv("HIL_ARM64_STAGE2", mode)
        assert wa.stage2_mode() == expected
    # CI forces host: a machine without qemu-user-static or binfmt_misc fails at once with
    # what to install, instead of taking the VM's path (hours)
    monkeypatch.setenv("HIL_ARM64_STAGE2", "host")
    with pytest.raises(wa.Arm64Error, match="HIL_ARM64_STAGE2=host, but .*qemu-user-static"):
        wa.stage2_mode()
    monkeypatch.setenv("HIL_ARM64_STAGE2", "fast")
    with pytest.raises(wa.Arm64Error, match="expected auto, host or vm"):
        wa.stage2_mode()


def test_stage2_host_needs_a_writable_binfmt_register(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    qemu, conf, binfmt = tmp_path / "qemu-aarch64", tmp_path / "qemu-aarch64.conf", tmp_path / "b"
    qemu.write_bytes(b"")
    conf.write_text(
        ":qemu-aarch64:M::\\x7fELF:\\xff:/usr/libexec/qemu-binfmt/aarch64-binfmt-P:OCPF\n"
    )
    binfmt.mkdir()
    (binfmt / "register").write_text("")
    monkeypatch.setattr(wa, "QEMU_USER", qemu)
    monkeypatch.setattr(wa, "DEBIAN_BINFMT", conf)
    monkeypatch.setattr(wa, "BINFMT", binfmt)
    monkeypatch.setenv("HIL_ARM64_STAGE2", "host")
    writable = {"ok": True}
    monkeypatch.setattr(wa.os, "access", lambda p, mode: writable["ok"])
    assert wa.binfmt_problem() is None and wa.stage2_mode() == "host"
    writable["ok"] = False
    assert "not writable" in (wa.binfmt_problem() or "")
    with pytest.raises(wa.Arm64Error, match="not writable"):
        wa.stage2_mode()
