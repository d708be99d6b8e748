"""The config file: a section per SLAM component, and the flat [slam] keys of older files and
stored jobs read under their new names."""

import pytest
from pydantic import ValidationError

from slamdesk.config import LEGACY_SLAM_KEYS, PipelineConfig, SlamConfig, load_config
from slamdesk.errors import InputError

SECTIONED = """
[slam]
motion = "lidar"
[slam.filter]
particles = 12
memory_mib = 256.0
[slam.lidar_odometry]
search_window = 0.4
[slam.refinement]
enabled = false
[slam.matching]
finished_map_gauss_newton = 4
[map]
resolution = 0.04
"""

FLAT = """
[slam]
motion = "lidar"
particles = 12
filter_memory_mib = 256.0
lo_search_window = 0.4
refine_scans = false
refine_gauss_newton = 4
[map]
resolution = 0.04
"""


def test_sections_read_and_the_flat_keys_of_older_files_give_the_same_config(tmp_path):
    (tmp_path / "new.toml").write_text(SECTIONED)
    (tmp_path / "old.toml").write_text(FLAT)
    new, old = load_config(tmp_path / "new.toml"), load_config(tmp_path / "old.toml")
    assert new.slam.filter.particles == 12 and new.slam.lidar_odometry.search_window == 0.4
    assert not new.slam.refinement.enabled and new.slam.matching.finished_map_gauss_newton == 4
    assert new.slam.motion == "lidar" and new.map.resolution == 0.04
    assert old.model_dump() == new.model_dump()
    # a job stored before the sections (its config as JSON) runs with the same settings
    stored = {"slam": {"particles": 12, "lo_search_window": 0.4, "motion": "lidar"}}
    cfg = PipelineConfig.model_validate(stored)
    assert (cfg.slam.filter.particles, cfg.slam.lidar_odometry.search_window) == (12, 0.4)
    assert cfg.slam.filter.resample_threshold == SlamConfig().filter.resample_threshold  # the rest: defaults


def test_a_setting_given_twice_or_misspelt_is_refused_naming_the_file_and_field(tmp_path):
    path = tmp_path / "both.toml"
    path.write_text("[slam]\nparticles = 3\n[slam.filter]\nparticles = 4\n")
    with pytest.raises(InputError, match=r"both.toml, field slam: .*particles and filter.particles are the same setting"):
        load_config(path)
    path.write_text("[slam.filter]\npartcles = 4\n")
    with pytest.raises(InputError, match=r"field slam.filter.partcles"):
        load_config(path)
    path.write_text("[slam.lidar_odometry]\nsearch_window = 0.3\nparticles = 4\n")  # another section's key
    with pytest.raises(InputError, match=r"field slam.lidar_odometry.particles"):
        load_config(path)


def test_every_flat_key_has_a_home_and_updated_checks_what_it_changes():
    cfg = SlamConfig()
    for old, (section, new) in LEGACY_SLAM_KEYS.items():
        assert new in type(getattr(cfg, section)).model_fields, old
        assert old not in SlamConfig.model_fields
    changed = PipelineConfig().updated({"slam.filter.particles": 5, "map.resolution": 0.1})
    assert changed.slam.filter.particles == 5 and changed.map.resolution == 0.1
    assert PipelineConfig().slam.filter.particles == 30  # the original is untouched
    with pytest.raises(ValidationError):
        PipelineConfig().updated({"slam.filter.particles": 0})  # particles >= 1, as in a file
    with pytest.raises(ValueError, match="no field 'slam.filter.partcles'"):
        PipelineConfig().updated({"slam.filter.partcles": 5})
    with pytest.raises(ValueError, match="no section 'slam.filtr'"):
        PipelineConfig().updated({"slam.filtr.particles": 5})
