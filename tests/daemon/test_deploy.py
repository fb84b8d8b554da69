"""deploy/: the CAN setup scripts (arguments, root check, the ip calls) and the systemd units.

The scripts' happy paths run against a fake ``ip`` on PATH that logs its arguments, so no
device is created or changed; they need root (the scripts check it first) and are skipped
otherwise. The units are checked for the directives the deployment relies on and, where
``systemd-analyze`` exists, verified by it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
SETUP_VCAN = DEPLOY / "setup-vcan.sh"
SETUP_CAN0 = DEPLOY / "setup-can0.sh"
IS_ROOT = os.geteuid() == 0

FAKE_IP = """#!/usr/bin/env bash
# Fake ip(8): logs its arguments; `link show` answers from $FAKE_IP_DEVICES ("name:kind ...").
echo "$*" >> "$FAKE_IP_LOG"
if [[ "$*" == *"link show dev "* ]]; then
    name="${@: -1}"
    for entry in $FAKE_IP_DEVICES; do
        if [[ "${entry%%:*}" == "$name" ]]; then
            kind="${entry#*:}"
            echo "3: $name: <NOARP,UP> mtu 16 state UP\\    link/can \\    $kind state UP"
            exit 0
        fi
    done
    echo "Device \\"$name\\" does not exist." >&2
    exit 1
fi
exit 0
"""


def _run(script: Path, *arguments: str, env: dict[str, str] | None = None):
    return subprocess.run(
        ["bash", str(script), *arguments],
        capture_output=True,
        text=True,
        env=env,
        timeout=30,
        check=False,
    )


@pytest.fixture
def fake_ip(tmp_path: Path):
    """An environment whose PATH starts with a logging fake ``ip`` and ``modprobe``."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "ip").write_text(FAKE_IP, encoding="utf-8")
    (bin_dir / "modprobe").write_text("#!/usr/bin/env bash\nexit 0\n", encoding="utf-8")
    for tool in ("ip", "modprobe"):
        (bin_dir / tool).chmod(0o755)
    log = tmp_path / "ip.log"
    log.write_text("", encoding="utf-8")
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "FAKE_IP_LOG": str(log)}

    def calls() -> list[str]:
        return [line for line in log.read_text(encoding="utf-8").splitlines() if line]

    return env, calls


@pytest.mark.parametrize(
    ("script", "arguments", "message"),
    [
        (SETUP_VCAN, ("a", "b"), "usage"),
        (SETUP_VCAN, ("1vcan",), "invalid device name"),
        (SETUP_VCAN, ("vcan0123456789ab",), "at most 15 characters"),
        (SETUP_CAN0, ("--bitrate", "500"), "allowed 125000, 250000, 500000, 1000000"),
        (SETUP_CAN0, ("--bitrate", "500000x"), "--bitrate"),
        (SETUP_CAN0, ("--restart-ms", "0"), "allowed 1..60000"),
        (SETUP_CAN0, ("--restart-ms", "60001"), "allowed 1..60000"),
        (SETUP_CAN0, ("--restart-ms", "-5"), "--restart-ms"),
        (SETUP_CAN0, ("--txqueuelen", "0"), "allowed 1..1000"),
        (SETUP_CAN0, ("--txqueuelen", "1001"), "allowed 1..1000"),
        (SETUP_CAN0, ("--device",), "needs a value"),
        (SETUP_CAN0, ("--device", "can 0"), "network device name"),
        (SETUP_CAN0, ("--baud", "500000"), "unknown argument"),
    ],
)
def test_bad_arguments_exit_2_with_one_clear_line(
    script: Path, arguments: tuple[str, ...], message: str
) -> None:
    result = _run(script, *arguments)
    assert result.returncode == 2
    assert message in result.stderr or message in result.stdout


@pytest.mark.parametrize("script", [SETUP_VCAN, SETUP_CAN0])
def test_help_exits_0(script: Path) -> None:
    result = _run(script, "--help")
    assert result.returncode == 0 and "usage" in result.stdout


@pytest.mark.parametrize("script", [SETUP_VCAN, SETUP_CAN0])
def test_not_root_is_refused_before_touching_anything(script: Path) -> None:
    command = ["bash", str(script)]
    if IS_ROOT:
        if shutil.which("setpriv") is None:
            pytest.skip("needs setpriv to drop root")
        # The checkout may sit in a folder only root can enter (a CI clone in a mktemp -d
        # directory): give the unprivileged user its own readable copy of the script.
        readable = Path(tempfile.mkdtemp(prefix="pneusus-deploy-"))
        readable.chmod(0o755)
        copy = readable / script.name
        shutil.copy(script, copy)
        copy.chmod(0o755)
        command = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "bash", str(copy)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)
    assert result.returncode == 1
    assert "must run as root" in result.stderr


root_only = pytest.mark.skipif(not IS_ROOT, reason="the scripts check for root first")


@root_only
def test_setup_vcan_creates_and_brings_up(fake_ip) -> None:
    env, calls = fake_ip
    env["FAKE_IP_DEVICES"] = ""
    result = _run(SETUP_VCAN, env=env)
    assert result.returncode == 0, result.stderr
    assert "link add dev vcan0 type vcan" in calls()
    assert calls()[-1] == "link set dev vcan0 up"
    assert "vcan0 is up" in result.stdout


@root_only
def test_setup_vcan_is_idempotent(fake_ip) -> None:
    env, calls = fake_ip
    env["FAKE_IP_DEVICES"] = "vcan0:vcan"
    result = _run(SETUP_VCAN, "vcan0", env=env)
    assert result.returncode == 0, result.stderr
    assert not any(call.startswith("link add") for call in calls())
    assert calls()[-1] == "link set dev vcan0 up"


@root_only
def test_setup_vcan_refuses_a_name_taken_by_another_kind(fake_ip) -> None:
    env, calls = fake_ip
    env["FAKE_IP_DEVICES"] = "can0:can"
    result = _run(SETUP_VCAN, "can0", env=env)
    assert result.returncode == 1 and "not a vcan device" in result.stderr
    assert not any("set" in call for call in calls())


@root_only
def test_setup_can0_configures_in_order(fake_ip) -> None:
    env, calls = fake_ip
    env["FAKE_IP_DEVICES"] = "can1:can"
    result = _run(SETUP_CAN0, "--device", "can1", "--bitrate", "1000000", "--restart-ms", "250",
                  env=env)
    assert result.returncode == 0, result.stderr
    assert [call for call in calls() if "show" not in call] == [
        "link set dev can1 down",
        "link set dev can1 type can bitrate 1000000 restart-ms 250",
        "link set dev can1 txqueuelen 16",
        "link set dev can1 up",
    ]


@root_only
def test_setup_can0_defaults(fake_ip) -> None:
    env, calls = fake_ip
    env["FAKE_IP_DEVICES"] = "can0:can"
    assert _run(SETUP_CAN0, env=env).returncode == 0
    assert "link set dev can0 type can bitrate 500000 restart-ms 100" in calls()


@root_only
@pytest.mark.parametrize(
    ("devices", "message"),
    [("", "no such network device can0"), ("can0:vcan", "setup-vcan.sh"),
     ("can0:dummy", "not a CAN device")],
)
def test_setup_can0_refuses_missing_or_wrong_devices(fake_ip, devices: str, message: str) -> None:
    env, calls = fake_ip
    env["FAKE_IP_DEVICES"] = devices
    result = _run(SETUP_CAN0, env=env)
    assert result.returncode == 1 and message in result.stderr
    assert not any(call.startswith("link set") for call in calls())


def _directives(unit: Path) -> dict[str, list[str]]:
    """Key -> values of a unit file (continuation lines joined, comments dropped)."""
    text = unit.read_text(encoding="utf-8").replace("\\\n", " ")
    values: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        key, _, value = line.partition("=")
        values.setdefault(key.strip(), []).append(" ".join(value.split()))
    return values


@pytest.mark.parametrize(
    ("unit", "command"),
    [
        ("pneusus-hil.service", "pneusus-hil run --config /etc/pneusus-hil/ecu.toml"),
        ("pneusus-emulator.service", "pneusus-emulator --timing realtime --interface socketcan"),
    ],
)
def test_units_have_the_directives_the_deployment_relies_on(unit: str, command: str) -> None:
    directives = _directives(DEPLOY / unit)
    assert command in directives["ExecStart"][0]
    assert directives["Restart"] == ["on-failure"] and directives["RestartSec"]
    assert directives["BindsTo"] == ["sys-subsystem-net-devices-can0.device"]
    assert "sys-subsystem-net-devices-can0.device" in directives["After"][0]
    assert directives["CPUSchedulingPolicy"] == ["fifo"]
    assert directives["CPUSchedulingPriority"] == directives["LimitRTPRIO"] == ["50"]
    assert "AF_CAN" in directives["RestrictAddressFamilies"][0].split()
    assert "RestrictRealtime" not in directives  # would forbid SCHED_FIFO
    assert "PrivateNetwork" not in directives  # would hide can0
    assert directives["SuccessExitStatus"] == ["130"] and directives["KillSignal"] == ["SIGINT"]
    environment = " ".join(directives["Environment"]).split()
    for variable in ("OPENBLAS_NUM_THREADS=1", "OMP_NUM_THREADS=1", "MKL_NUM_THREADS=1"):
        assert variable in environment  # no BLAS threads spinning at the unit's FIFO priority


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
@pytest.mark.parametrize("unit", ["pneusus-hil.service", "pneusus-emulator.service"])
def test_units_pass_systemd_analyze_verify(tmp_path: Path, unit: str) -> None:
    text = (DEPLOY / unit).read_text(encoding="utf-8")
    true = shutil.which("true") or "/bin/true"
    copy = tmp_path / unit  # the same unit with an executable that exists here
    for program in ("pneusus-hil", "pneusus-emulator"):
        text = text.replace(f"/opt/pneusus-hil/.venv/bin/{program}", true)
    copy.write_text(text, encoding="utf-8")
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(copy)],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 0, result.stderr
    # verify exits 0 on unknown keys and unparsable values, but says it is "ignoring" them
    assert "ignoring" not in result.stderr and "Unknown" not in result.stderr, result.stderr
