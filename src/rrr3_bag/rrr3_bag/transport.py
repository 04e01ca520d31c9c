"""How a recorder in its own process receives: over UDP, never Fast DDS's shared memory (no rclpy import).

A Fast DDS writer that sends over shared memory to a reader whose process is stopped (SIGSTOP, Ctrl-Z)
waits for it: the middleware's watchdog marks the frozen reader's port as dead, and every later send to that
reader tries to open the port again and waits up to the port's health-check timeout (1 s) each time. The
loop's nodes publishing to a stopped recorder stalled this way (bench/bench_stopped_reader.py compares the
two transports). The recorder's participant therefore asks for its data on UDP locators (its default unicast
locators; the RMW's transports stay as they are for what it sends): writers reach it by a socket send, which
never waits for the reader. A stopped recorder then only
misses messages (counted), the loop goes on.

The profile applies to one process, set through Fast DDS's own profile variable before the participant
exists. A user's own Fast DDS profile wins (then add the profile's defaultUnicastLocatorList to it), and
another RMW is left alone. (A data_reader profile with the same locator works too, but makes Fast DDS print
a QoS-check error at start-up.)
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

PROFILE_FILE = "fastdds_udp_readers.xml"
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
FASTDDS_RMW = "rmw_fastrtps_cpp"  # rmw_fastrtps_dynamic_cpp reads the same profiles, but is not used here


def udp_readers_profile(env: Mapping[str, str], share: Path | None) -> Path | None:
    """The profile to give this process (share/rrr3_bag/fastdds_udp_readers.xml), or None: another
    RMW, a Fast DDS profile of the user's, or no installed profile (`share` None or without the file)."""
    if env.get("RMW_IMPLEMENTATION", FASTDDS_RMW) != FASTDDS_RMW:
        return None
    if any(env.get(v) for v in PROFILE_VARIABLES):
        return None
    if share is None or not (share / PROFILE_FILE).is_file():
        return None
    return share / PROFILE_FILE


def installed_share() -> Path | None:
    """share/rrr3_bag of this installation, or None (run from a source tree without an install)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory("rrr3_bag"))
    except PackageNotFoundError:
        return None
