"""
Keep each run's DDS traffic to itself: a ROS domain of its own, found with a lock file.

A run takes the lowest free domain ID, held by an ``flock`` on a file in the temporary
directory for as long as it lasts, and keeps discovery to this machine unless asked otherwise.
"""

import fcntl
import os
import tempfile

FIRST_DOMAIN, LAST_DOMAIN = 1, 101  # 0 is everyone's default; > 101 clashes with ports on Linux
# What a user may have chosen of Fast DDS's transports: then a restart keeps it.
TRANSPORT_CHOICES = ('FASTDDS_BUILTIN_TRANSPORTS', 'FASTRTPS_DEFAULT_PROFILES_FILE',
                     'FASTDDS_DEFAULT_PROFILES_FILE', 'ROS_LOCALHOST_ONLY')


class DomainLock:
    """A ROS domain ID held for this process (``with DomainLock() as domain_id: ...``)."""

    def __init__(self, domain_id=None):
        self.domain_id = domain_id
        self._file = None

    @staticmethod
    def path_of(domain_id: int) -> str:
        """Return the lock file of a domain."""
        return os.path.join(tempfile.gettempdir(), f'rmlgs_ros-domain-{domain_id}.lock')

    def acquire(self) -> int:
        """Take the requested domain, or the lowest free one; return its ID."""
        ids = [self.domain_id] if self.domain_id is not None else \
            range(FIRST_DOMAIN, LAST_DOMAIN + 1)
        for domain_id in ids:
            f = open(self.path_of(domain_id), 'a')
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            self._file, self.domain_id = f, domain_id
            return domain_id
        raise RuntimeError(f'no free ROS domain ID in {list(ids)}: other runs on this machine '
                           'hold them')

    def fileno(self) -> int:
        """Return the lock file's descriptor: a child that inherits it holds the domain too."""
        return self._file.fileno()

    def release(self) -> None:
        """Give the domain back."""
        if self._file:
            self._file.close()
            self._file = None

    def __enter__(self) -> int:
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def isolated_env(domain_id: int, localhost: bool = True) -> dict:
    """Return an environment whose ROS 2 processes use ``domain_id`` (and only this machine)."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    if localhost:
        if env.get('ROS_DISTRO') == 'humble':
            env['ROS_LOCALHOST_ONLY'] = '1'
        else:
            env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    else:
        env.pop('ROS_LOCALHOST_ONLY', None)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    return env


def transports_after_crash(env, profile: str, maps: str = '/proc/self/maps') -> dict:
    """
    Return what a node restarted after a crash adds to ``env``: Fast DDS on UDP alone.

    Fast DDS's shared memory can leave a SIGKILLed process's successor without data from old peers
    (eProsima/Fast-DDS#2811, #5053, #5469). Under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    rmw_fastrtps sets the transports itself, so the successor takes ``SYSTEM_DEFAULT`` and
    ``profile`` (an XML file of LOCALHOST's settings on UDP); on a wider range
    ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``. Nothing when the user chose the transports, or when this
    process does not run Fast DDS (read from ``maps``).
    """
    if any(name in env for name in TRANSPORT_CHOICES):
        return {}
    try:
        with open(maps) as f:
            loaded = f.read()
    except OSError:
        return {}
    if 'libfastdds.so' in loaded:  # Fast DDS 3 (Kilted on)
        variable = 'FASTDDS_DEFAULT_PROFILES_FILE'
    elif 'libfastrtps.so' in loaded:  # Fast DDS 2 (Jazzy)
        variable = 'FASTRTPS_DEFAULT_PROFILES_FILE'
    else:
        return {}
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST':
        return {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT', variable: profile}
    return {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
