"""Differences between Blender 4.5 LTS and Blender 5.x that several modules meet.

Checked by feature (an RNA property or parameter present or not), not by version number.
"""

from __future__ import annotations

# ImageFormatSettings.media_type (5.0+) for each file format that is not a plain image.
_MEDIA_TYPES = {"FFMPEG": "VIDEO", "OPEN_EXR_MULTILAYER": "MULTI_LAYER_IMAGE"}


def set_file_format(settings, file_format: str) -> None:
    """Set an ``ImageFormatSettings`` to ``file_format`` (``PNG``, ``OPEN_EXR``, ``FFMPEG`` ...).

    Blender 5.0 first chooses a media type (image, multilayer image, video) and offers
    only that type's formats; 4.5 has no media type and takes any format directly.
    """
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = _MEDIA_TYPES.get(file_format, "IMAGE")
    settings.file_format = file_format
