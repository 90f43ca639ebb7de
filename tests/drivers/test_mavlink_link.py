"""Link health state machine: loss within three missed heartbeats, restoration, rates."""

from __future__ import annotations

import pytest

from drivers.mavlink.link import LinkMonitor, LinkState, RateMeter


def test_connecting_until_the_first_vehicle_heartbeat():
    monitor = LinkMonitor()
    assert monitor.update(100.0) is LinkState.CONNECTING
    assert monitor.heartbeat_age_s(100.0) is None
    assert monitor.on_vehicle_heartbeat(100.5) is LinkState.CONNECTED
    assert monitor.heartbeat_age_s(101.0) == pytest.approx(0.5)


def test_loss_is_declared_after_three_missed_heartbeats_not_before():
    monitor = LinkMonitor(heartbeat_interval_s=1.0, loss_heartbeats=3)
    monitor.on_vehicle_heartbeat(10.0)
    assert monitor.update(12.9) is LinkState.CONNECTED  # two missed: still connected
    assert monitor.update(13.01) is LinkState.LOST
    assert monitor.losses == 1
    assert monitor.lost_since_s == pytest.approx(13.01)


def test_heartbeat_after_loss_restores_and_counts_a_reconnection():
    monitor = LinkMonitor()
    monitor.on_vehicle_heartbeat(0.0)
    monitor.update(5.0)
    assert monitor.on_vehicle_heartbeat(6.0) is LinkState.CONNECTED
    assert (monitor.losses, monitor.reconnections) == (1, 1)
    assert monitor.lost_since_s is None


def test_transport_failure_is_loss_at_once():
    monitor = LinkMonitor()
    monitor.on_vehicle_heartbeat(0.0)
    assert monitor.on_transport_failed(0.1) is LinkState.LOST
    assert monitor.losses == 1
    monitor.on_transport_reopened()
    assert monitor.transport_reopens == 1
    assert monitor.state is LinkState.LOST  # until the vehicle is heard again


def test_closed_stays_closed():
    monitor = LinkMonitor()
    monitor.close()
    assert monitor.on_vehicle_heartbeat(1.0) is LinkState.CLOSED
    assert monitor.update(10.0) is LinkState.CLOSED


def test_rates_count_the_last_window_per_message_type():
    meter = RateMeter(window_s=2.0)
    for i in range(20):
        meter.record("ATTITUDE", 10.0 + i * 0.1)  # 10 Hz for 2 s
    meter.record("HEARTBEAT", 11.0)
    rates = meter.rates_hz(11.95)
    assert rates["ATTITUDE"] == pytest.approx(10.0)
    assert rates["HEARTBEAT"] == pytest.approx(0.5)
    assert "HEARTBEAT" not in meter.rates_hz(13.5)  # fell out of the window


def test_monitor_rejects_nonsense_settings():
    with pytest.raises(ValueError, match="positive"):
        LinkMonitor(heartbeat_interval_s=0.0)
    with pytest.raises(ValueError, match="positive"):
        RateMeter(window_s=0.0)
