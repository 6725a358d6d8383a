"""The virtual Net F/T box serves the PyPI clients ``netft`` (module NetFT) and ``pynetft``.

* pynetft takes host, RDT port and HTTP port as parameters: the server runs on ephemeral
  ports, pynetft fetches /netftapi2.xml itself and converts counts with what it read.
* NetFT's ``Sensor(ip)`` has no port parameter: it connects its UDP socket to 49152 in the
  constructor. The test serves on 127.0.0.1:49152 when that port is free; if another
  process holds it, the test points this one Sensor instance's socket at an ephemeral port
  (``sensor.sock.connect``), the library's module and class stay untouched.
Values must equal the held wrench within one count.
"""

from __future__ import annotations

import time
import warnings

import pytest

from sdhs.net.rdt import RDT_PORT, Calibration
from sdhs.net.rdt_server import HoldWrench, RdtServer

pytestmark = pytest.mark.timing  # wall-clock bounds on loopback: make test runs it in its serial part

NetFT = pytest.importorskip("NetFT")
pynetft = pytest.importorskip("pynetft")

WRENCH = (12.25, -7.5, 250.0, 1.5, -0.75, 0.125)
CPF = 100_000.0
CPT = 2_000_000.0
CAL = Calibration(CPF, CPT, "N", "N-m")
COUNTS = tuple(int(round(v * s)) for v, s in zip(WRENCH, CAL.scale_si_to_counts()))


@pytest.fixture
def ephemeral_box():
    src = HoldWrench(WRENCH)
    with RdtServer(src, rdt_port=0, http_port=0, calibration=CAL) as box:
        yield box


# ---- pynetft ---------------------------------------------------------------------------------


def test_pynetft_client_reads_held_wrench(ephemeral_box):
    box = ephemeral_box
    cfg = pynetft.Config(
        sensor_host="127.0.0.1",
        rdt_port=box.rdt_port,
        http_port=box.http_port,
        receive_timeout=0.5,
        configuration_timeout=1.0,
        recovery_policy=pynetft.RecoveryPolicy.FAIL_STOP,
    )
    with pynetft.Client(cfg) as client:
        it = client.samples(timeout=1.0)
        samples = [next(it) for _ in range(100)]
        health = client.health()
    assert all(s.raw_wrench == COUNTS for s in samples)
    for s in samples:
        for got, want in zip(s.force, WRENCH[:3]):
            assert abs(got - want) <= 1.0 / CPF
        for got, want in zip(s.torque, WRENCH[3:]):
            assert abs(got - want) <= 1.0 / CPT
        assert s.force_unit is pynetft.ForceUnit.NEWTON and s.torque_unit is pynetft.TorqueUnit.NEWTON_METER
    seqs = [s.rdt_sequence for s in samples]
    assert seqs == sorted(seqs) and seqs[0] >= 1
    cal = health.sensor_configuration.calibration
    assert (cal.counts_per_force_unit, cal.counts_per_torque_unit) == (CPF, CPT)
    assert health.sensor_configuration.product_name == "sdhs virtual Net F/T"
    assert health.malformed_count == 0 and health.out_of_order_count == 0 and health.duplicate_count == 0
    assert box.stats()["http_requests"] >= 1
    assert box.stats()["requests"]["start_realtime"] >= 1


def test_pynetft_stop_and_bias_reach_the_server(ephemeral_box):
    box = ephemeral_box
    cfg = pynetft.Config(sensor_host="127.0.0.1", rdt_port=box.rdt_port, http_port=box.http_port)
    with pynetft.Client(cfg) as client:
        assert client.wait_for_first_sample(1.0)
        client.bias()
        end = time.monotonic() + 2.0
        zero = None
        it = client.samples(timeout=1.0)
        while time.monotonic() < end:
            s = next(it)
            if s.raw_wrench == (0, 0, 0, 0, 0, 0):
                zero = s
                break
        assert zero is not None and zero.force == (0.0, 0.0, 0.0)
    end = time.monotonic() + 2.0
    while box.stats()["streaming"] and time.monotonic() < end:
        time.sleep(0.01)
    st = box.stats()
    assert st["requests"]["set_software_bias"] == 1
    assert st["requests"]["stop"] >= 1 and not st["streaming"]
    assert st["bias_counts"] == list(COUNTS)


def test_pynetft_legacy_adapter(ephemeral_box):
    box = ephemeral_box
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        legacy = pynetft.NetFT("127.0.0.1", port=box.rdt_port, count_per_force=CPF, count_per_torque=CPT)
    legacy.connect()
    try:
        raw = legacy.get_data()
        conv = legacy.get_converted_data()
    finally:
        legacy.disconnect()
    assert tuple(raw.FTData) == COUNTS
    # the adapter's override declares N and N-mm; its conversion is counts / counts-per-unit
    assert conv.FTData[:3] == pytest.approx([c / CPF for c in COUNTS[:3]], abs=0)
    assert conv.FTData[3:] == pytest.approx([c / CPT for c in COUNTS[3:]], abs=0)


# ---- NetFT (hard-wired to UDP 49152) ----------------------------------------------------------


@pytest.fixture
def netft_sensor():
    """(server, sensor, how): serve on 127.0.0.1:49152 if free, else retarget this Sensor."""
    src = HoldWrench(WRENCH)
    try:
        box = RdtServer(src, rdt_port=RDT_PORT, http_port=None, calibration=CAL)
        how = "port 49152"
    except OSError:
        box = RdtServer(src, rdt_port=0, http_port=None, calibration=CAL)
        how = "retargeted instance socket"
    box.start()
    sensor = NetFT.Sensor("127.0.0.1")
    if box.rdt_port != sensor.port:
        sensor.sock.connect(("127.0.0.1", box.rdt_port))
        sensor.port = box.rdt_port
    sensor.sock.settimeout(1.0)  # NetFT's recv has no timeout of its own
    try:
        yield box, sensor, how
    finally:
        sensor.stream = False
        sensor.sock.close()
        box.close()


def test_netft_single_and_counted_measurements(netft_sensor):
    box, sensor, how = netft_sensor
    m = sensor.getMeasurement()  # command 0x0002, count 1
    assert tuple(m) == COUNTS, how
    sensor.getMeasurements(5)
    got = [tuple(sensor.receive()) for _ in range(5)]
    assert got == [COUNTS] * 5
    # NetFT gives counts: divided by counts-per-unit they are the held wrench within one count
    for c, want, cpu in zip(m, WRENCH, (CPF,) * 3 + (CPT,) * 3):
        assert abs(c / cpu - want) <= 1.0 / cpu
    assert box.stats()["records_sent"] == 6
    assert box.stats()["requests"]["start_realtime"] == 2


def test_netft_streaming_and_stop(netft_sensor):
    box, sensor, how = netft_sensor
    sensor.startStreaming(handler=False)  # count 0: infinite
    got = [tuple(sensor.receive()) for _ in range(50)]
    assert got == [COUNTS] * 50, how
    sensor.stopStreaming()  # sleeps 0.1 s, then sends 0x0000
    end = time.monotonic() + 2.0
    while box.stats()["streaming"] and time.monotonic() < end:
        time.sleep(0.01)
    assert not box.stats()["streaming"]
    assert box.stats()["requests"]["stop"] == 1


def test_netft_tare_removes_the_mean(netft_sensor):
    _, sensor, how = netft_sensor
    mean = sensor.tare(n=5)
    assert mean == pytest.approx(list(COUNTS)), how
    sensor.getMeasurement()
    assert sensor.measurement() == pytest.approx([0.0] * 6, abs=1e-6)
