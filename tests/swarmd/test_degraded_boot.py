"""Degraded, visible boot: `swarmd` with its laser unplugged comes up anyway (systemd READY with a
degraded STATUS on a real notify socket, liveliness token declared, the fault in its status and
events, the wheels stopped whatever it is told), retries the device, and drives once it is
plugged in, without a restart."""

import math
import socket
import threading

from deploy_rig import SWARM, Station, wait_for
from swarmd.heartbeat import HeartbeatSender
from swarmd.station import Commander


def test_a_missing_device_at_boot_leaves_the_agent_up_degraded_until_it_is_plugged_in(tmp_path):
    st = Station(tmp_path, {"r1": (6.0, 4.6, math.pi / 2)})
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify.sock"))
    notify.settimeout(30)
    hb = HeartbeatSender(st.session, SWARM, period_s=0.2).start()
    cmd = Commander(st.session, SWARM, source="test")
    try:
        st.ems["r1"].urg.unplug()  # the laser's USB cable is out when the robot boots
        proc = st.spawn("r1", env={"NOTIFY_SOCKET": str(tmp_path / "notify.sock")},
                        driver_retry_s=0.5)
        ready = notify.recv(4096).decode()
        assert ready.startswith("READY=1\nSTATUS=degraded: urg missing (no such device"), ready
        notes = []

        def read_notes():  # what systemd would be told from here on
            while True:
                try:
                    notes.append(notify.recv(4096).decode())
                except OSError:  # closed at the end of the test, or timed out
                    return

        threading.Thread(target=read_notes, daemon=True).start()
        wait_for(lambda: "r1" in cmd.robots(), 5, what="r1's liveliness token")  # it is on the bus
        st_ = wait_for(lambda: (s := st.listener.status.get("r1")) and any("urg" in f for f in s["faults"]) and s, 10,
                       what="the laser's fault in status")
        assert not st_["moving_allowed"] and st_["drivers"]["urg"].startswith("missing: no such device")
        assert any("urg" in e["detail"] for e in st.listener.find("fault", "r1"))
        out = cmd.control("start", timeout_s=5)  # told to go: acknowledged, but it will not move
        assert out.ok and "urg" in out.acks["r1"]["detail"], out.lines()
        wait_for(lambda: st.still("r1"), 1, what="wheels still")
        assert proc.poll() is None

        st.ems["r1"].urg.replug()
        wait_for(lambda: any("urg" in e["detail"] for e in st.listener.find("fault_cleared", "r1")), 15,
                 what="the laser's fault cleared")
        # free to move (a lone robot has no neighbour to line up with, so it is not asked to)
        wait_for(lambda: st.listener.status["r1"]["moving_allowed"] and not st.listener.status["r1"]["faults"], 10,
                 what="moving allowed")
        assert proc.poll() is None  # the same process all along: no restart loop
        assert "DEGRADED: urg missing" in (tmp_path / "r1.log").read_text()  # the journal line
        # systemd's STATUS followed the faults: `systemctl status swarmd` showed what held it, then "running"
        wait_for(lambda: notes and notes[-1] == "STATUS=running", 5, what="STATUS=running")
        assert any("missing:urg" in n for n in notes)
    finally:
        cmd.close()
        hb.stop()
        notify.close()
        st.close()
