"""Fast DDS settings for runs over real (lossy) networks, as an XML profile.

Reliable delivery repairs a lost sample only when the writer's next heartbeat reaches
the reader. With Fast DDS's defaults (a heartbeat every 3 s, NACK response and
suppression delays) a lockstep run under 10 % loss stalls for seconds at nearly every
tick, past the input timeout. The profile makes
the writers heartbeat every `heartbeat_ms` while samples are unacknowledged and
answer NACKs at once, and the readers acknowledge at once.
"""

from __future__ import annotations

from pathlib import Path


def _duration(ms: float) -> str:
    ns = int(round(ms * 1e6))
    return f"<sec>{ns // 1_000_000_000}</sec><nanosec>{ns % 1_000_000_000}</nanosec>"


def endpoint_profiles_xml(heartbeat_ms: float) -> str:
    """The writer and reader profiles (inside <profiles>); empty for Fast DDS's defaults."""
    if heartbeat_ms <= 0:
        return ""
    zero = _duration(0)
    return f"""    <data_writer profile_name="caterpillar_writer" is_default_profile="true">
      <times>
        <initialHeartbeatDelay>{zero}</initialHeartbeatDelay>
        <heartbeatPeriod>{_duration(heartbeat_ms)}</heartbeatPeriod>
        <nackResponseDelay>{zero}</nackResponseDelay>
        <nackSupressionDuration>{zero}</nackSupressionDuration>
      </times>
    </data_writer>
    <data_reader profile_name="caterpillar_reader" is_default_profile="true">
      <times>
        <initialAcknackDelay>{zero}</initialAcknackDelay>
        <heartbeatResponseDelay>{zero}</heartbeatResponseDelay>
      </times>
    </data_reader>
"""


def participant_profile_xml(participant_id: int) -> str:
    """The default participant profile (inside <profiles>) that gives the participant the id `participant_id`."""
    return f"""    <participant profile_name="caterpillar_participant" is_default_profile="true">
      <rtps><participantID>{participant_id}</participantID></rtps>
    </participant>
"""


def profile_xml(heartbeat_ms: float, participant_id: int | None = None) -> str:
    """The Fast DDS XML profiles file for lossy links (no endpoint profiles when heartbeat_ms <= 0), with
    `participant_id` the participant's id (else Fast DDS picks the lowest free one)."""
    participant = participant_profile_xml(participant_id) if participant_id is not None else ""
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- caterpillar: reliable repair for lossy links, a respawned process's participant id (caterpillar_bringup/net/dds.py) -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
{endpoint_profiles_xml(heartbeat_ms)}{participant}  </profiles>
</dds>
"""


def write_profile(directory: Path, heartbeat_ms: float, participant_id: int | None = None,
                  name: str = "fastdds_profile.xml") -> Path:
    """Write the profile (`profile_xml`) to `directory`/`name`; return its path."""
    path = Path(directory) / name
    path.write_text(profile_xml(heartbeat_ms, participant_id))
    return path


# RTPS 9.6.1.1 with Fast DDS's port gains: a participant's user-data unicast port on `domain`; ids above
# MAX_PARTICIPANT_ID would run into the next domain's ports
MAX_PARTICIPANT_ID = 119


def user_unicast_port(domain: int, participant_id: int) -> int:
    """The port of a participant's user-data unicast locator (UDP, and the shared-memory port of that number)."""
    return 7400 + 250 * domain + 11 + 2 * participant_id


def unused_participant_id(domain: int, shm_dir: Path = Path("/dev/shm"), lowest: int = 64) -> int | None:
    """The highest participant id on `domain` whose shared-memory port is not in `shm_dir`: no process on
    this machine listens there now or did (a port outlives its listener), None if all from `lowest` up have one.
    Fast DDS gives a new participant the lowest free id, so a process started after one that was killed
    gets the killed one's id and opens its port, which the live writers still have mapped."""
    for pid in range(MAX_PARTICIPANT_ID, lowest - 1, -1):
        if not (Path(shm_dir) / f"fastrtps_port{user_unicast_port(domain, pid)}").exists():
            return pid
    return None
