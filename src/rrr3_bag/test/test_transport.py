"""Which profile the recorder's process gives its DDS readers (rrr3_bag.transport)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from rrr3_bag.transport import PROFILE_FILE, PROFILE_VARIABLES, installed_share, udp_readers_profile

SOURCE_PROFILE = Path(__file__).resolve().parents[1] / "config" / PROFILE_FILE
NS = {"dds": "http://www.eprosima.com"}


@pytest.fixture
def share(tmp_path: Path) -> Path:
    (tmp_path / PROFILE_FILE).write_text(SOURCE_PROFILE.read_text())
    return tmp_path


def test_fast_dds_without_a_profile_of_the_users_gets_the_udp_readers(share: Path) -> None:
    assert udp_readers_profile({}, share) == share / PROFILE_FILE
    assert udp_readers_profile({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", PROFILE_VARIABLES[0]: ""}, share) == \
        share / PROFILE_FILE


@pytest.mark.parametrize("env", [{"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
                                 {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
                                 {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}])
def test_a_users_profile_or_another_rmw_is_left_alone(share: Path, env: dict[str, str]) -> None:
    assert udp_readers_profile(env, share) is None


def test_no_installed_profile_means_none(tmp_path: Path) -> None:
    assert udp_readers_profile({}, None) is None
    assert udp_readers_profile({}, tmp_path) is None  # a share folder without the file


def test_the_profile_makes_the_participant_receive_over_udp_only() -> None:
    root = ET.parse(SOURCE_PROFILE).getroot()
    parts = root.findall("dds:profiles/dds:participant", NS)
    assert len(parts) == 1 and parts[0].get("is_default_profile") == "true"
    locators = parts[0].findall("dds:rtps/dds:defaultUnicastLocatorList/dds:locator", NS)
    assert [[child.tag for child in loc] for loc in locators] == [[f"{{{NS['dds']}}}udpv4"]]
    # The transports stay the RMW's (it adds its own under localhost discovery), and no reader has locators.
    assert not root.findall(".//dds:userTransports", NS) and not root.findall(".//dds:data_reader", NS)


def test_the_installed_share_holds_the_profile() -> None:
    share = installed_share()
    assert share is not None and (share / PROFILE_FILE).read_text() == SOURCE_PROFILE.read_text()
