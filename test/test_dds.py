"""The one-host Fast DDS profile that `twoview-servo sim` and `bench` give their processes."""
import xml.etree.ElementTree as ET

from twoview_servo_ros.processes.dds import ONE_HOST_PROFILE, apply_one_host_profile
from twoview_servo_ros.core.params import config_path

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_profile_is_set_only_where_nothing_else_is_chosen():
    env = {}
    path = apply_one_host_profile(env)
    assert path and env['FASTRTPS_DEFAULT_PROFILES_FILE'] == path
    assert path.endswith(ONE_HOST_PROFILE)
    for chosen in ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/elsewhere.xml'},
                   {'FASTDDS_DEFAULT_PROFILES_FILE': '/elsewhere.xml'},
                   {'FASTRTPS_DEFAULT_PROFILES_FILE': ''},          # empty: opted out
                   {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}):
        env = dict(chosen)
        assert apply_one_host_profile(env) is None and env == chosen


def test_profile_carries_an_image_in_shared_memory_and_stays_on_loopback():
    root = ET.parse(config_path(ONE_HOST_PROFILE)).getroot()
    tds = {td.find('p:transport_id', NS).text: td
           for td in root.iter(f'{{{NS["p"]}}}transport_descriptor')}
    shm = [td for td in tds.values() if td.find('p:type', NS).text == 'SHM']
    udp = [td for td in tds.values() if td.find('p:type', NS).text == 'UDPv4']
    assert len(shm) == 1 and int(shm[0].find('p:segment_size', NS).text) >= 2 * 640 * 480 * 3
    assert [a.text for a in udp[0].iter(f'{{{NS["p"]}}}address')] == ['127.0.0.1']
    part = root.find('p:participant', NS)
    assert part.get('is_default_profile') == 'true'
    used = [t.text for t in part.iter(f'{{{NS["p"]}}}transport_id')]
    assert sorted(used) == sorted(tds)
    assert part.find('p:rtps/p:useBuiltinTransports', NS).text == 'false'
