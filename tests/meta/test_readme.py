"""The README opens with the two fresh-machine commands, and .ci/run runs the second one."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def first_block_commands() -> list[str]:
    lines = (ROOT / "README.md").read_text().splitlines()
    start = lines.index("```sh")
    end = lines.index("```", start + 1)
    return lines[start + 1 : end]


def test_readme_opens_with_install_and_demo_then_install_and_test() -> None:
    run, test = first_block_commands()
    assert "pip install" in run and run.endswith("hilbridge demo")
    assert "pip install" in test and "pytest" in test
    assert "hil/with-vcan" in test and "-m vcan" in test  # the vcan tests really run
    # the arm64 board smoke test runs too, its image built where binfmt_misc makes it fast
    # (HIL_ARM64_STAGE2=host: fail at once with the reason rather than take hours)
    assert "-m arm64_smoke" in test and "HIL_ARM64_STAGE2=host" in test
    for package in ("qemu-system-arm", "qemu-user-static", "debootstrap", "e2fsprogs"):
        assert f" {package} " in test, package


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    assert "sed -n 2p" in ci and "README.md" in ci and 'eval "$cmd"' in ci
