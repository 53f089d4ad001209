"""`tiltrack ros console` across processes over DDS (loopback): the simulator, the controller
node and the console node each in their own process, the page in a headless Chromium. A click
on the emergency stop zeroes `cmd_vel` within 100 ms, latched until resume; a set point set on
the page reaches the controller node's parameters, a bad gain is refused with its reason."""

import threading
import time
from pathlib import Path
from typing import Any

from tests.browser import chromium, wait_for
from tests.conftest import require_extra
from tests.ros.support import Probe, fresh_domain, start, stop, wait_for_line

require_extra("rclpy")
for _module in ("starlette", "uvicorn", "selenium"):
    require_extra(_module)


def _reply(driver: Any, count: int) -> dict[str, Any]:
    return wait_for(driver, f"return window.tiltrack.replies[{count - 1}] || null")  # type: ignore[no-any-return]


def test_the_ros_console_stops_the_robot_and_sets_the_controllers_parameters(
        tmp_path: Path) -> None:
    require_extra("cv2")
    from geometry_msgs.msg import Twist
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import QoSProfile

    domain = fresh_domain()
    probe = Probe(domain)
    twists: list[tuple[float, float, float]] = []  # (wall time [s since the epoch], v, w)
    probe.node.create_subscription(Twist, "cmd_vel", lambda m: twists.append(
        (time.time(), m.linear.x, m.angular.z)), QoSProfile(depth=100))
    spinning = threading.Event()
    spinner = threading.Thread(target=lambda: probe.spin_until(spinning.is_set, 180))
    logs = {name: tmp_path / f"{name}.log" for name in ("controller", "console", "sim")}
    controller = start(["ros", "controller", "--ros-args", "-p", "use_sim_time:=true"], domain,
                       logs["controller"])
    console = start(["ros", "console", "--port", "0", "--video", "--duration", "120"], domain,
                    logs["console"])
    sim = None
    try:
        wait_for_line(logs["controller"], "tracking on", 60)
        wait_for_line(logs["console"], "console: http://127.0.0.1:", 60)
        url = next(line for line in logs["console"].read_text().splitlines()
                   if line.startswith("console: ")).split(" ")[1]
        sim = start(["ros", "sim", "static", "--duration", "14", "--vision", "blob", "--image"],
                    domain, logs["sim"])
        spinner.start()
        with chromium() as driver:
            driver.get(url)
            wait_for(driver, "return window.tiltrack.states > 5 && window.tiltrack.frames > 5",
                     60)
            assert driver.find_element("id", "role").text == "operator"
            while not any(abs(v) + abs(w) > 0 for _, v, w in twists[-5:]):
                time.sleep(0.05)
            driver.find_element("id", "stop").click()
            assert _reply(driver, 1) == {"type": "done"}
            sent = driver.execute_script("return window.tiltrack.sent")[-1]["at"] / 1000.0
            time.sleep(1.5)  # latched
            after = [(t, v, w) for t, v, w in twists if t > sent]
            first_zero = next(t for t, v, w in after if v == 0.0 and w == 0.0)
            assert first_zero - sent <= 0.1, first_zero - sent
            assert all(v == 0.0 and w == 0.0 for t, v, w in after if t >= first_zero)
            assert "STOPPED" in driver.find_element("id", "mode").text

            driver.execute_script("document.getElementById('rho-0').value = '-1'")
            driver.find_element("id", "set-gains").click()
            assert _reply(driver, 2)["reason"].startswith("rho refused: controller.rho[0]")
            for i, value in enumerate(("6", "-4", "40")):
                driver.execute_script(f"document.getElementById('desired-{i}').value = "
                                      f"'{value}'")
            driver.find_element("id", "set-desired").click()
            assert _reply(driver, 3) == {"type": "done"}

            resumed = time.time()
            driver.find_element("id", "resume").click()
            assert _reply(driver, 4) == {"type": "done"}
            time.sleep(1.0)
            assert any(abs(v) + abs(w) > 0 for t, v, w in twists if t > resumed)
        client = probe.node.create_client(GetParameters, "/tiltrack_controller/get_parameters")
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(GetParameters.Request(names=["desired", "emergency_stop"]))
        end = time.monotonic() + 10
        while not future.done() and time.monotonic() < end:
            time.sleep(0.02)
        desired, emergency = future.result().values  # type: ignore[union-attr]
        assert list(desired.double_array_value) == [6.0, -4.0, 40.0]
        assert emergency.bool_value is False
    finally:
        spinning.set()
        if spinner.is_alive():
            spinner.join(10)
        for process in (sim, console, controller):
            if process is not None:
                stop(process)
        probe.close()
