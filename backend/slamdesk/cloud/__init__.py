"""The 3D coloured cloud: vertical scans placed along the trajectory (assembly), coloured from
the panoramas with occlusion (colour), and the LiDAR-camera calibration (calibration)."""

from .assembly import Cloud, assemble, remove_outliers, voxel_downsample
from .build import build_cloud
from .colour import ColourOptions, camera_poses, colour_cloud

__all__ = ["Cloud", "ColourOptions", "assemble", "build_cloud", "camera_poses", "colour_cloud",
           "remove_outliers", "voxel_downsample"]
