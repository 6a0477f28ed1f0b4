"""FrameOptions: the one table of a frame's defaults, checked where it is
made, and the constants Python reads from the core."""

from __future__ import annotations

import dataclasses

import pytest

import facerelight as fr
from facerelight import _core
from facerelight.cli import _frame_options, build_parser
from facerelight.rendering.bench import BENCH_OPTIONS
from facerelight.rendering.options import MAX_PCF_RADIUS, with_overrides
from facerelight.rendering.presets import preset
from facerelight.rendering.renderer import CORNEA_RADIUS_MM


def test_one_table_of_defaults() -> None:
    assert dataclasses.asdict(fr.FrameOptions()) == {
        "doubling_passes": None,
        "paper_doubling": False,
        "lighting": "auto",
        "shading": "auto",
        "shadows": True,
        "pcf_radius": 1,
        "soft_shadows": False,
        "eyes": True,
        "force_all_passes": False,
        "cull_back_faces": False,
        "reuse_lights": False,
        "readback": "float32",
    }


def test_constants_come_from_the_core_as_written() -> None:
    assert fr.MAX_LIGHTS == _core.MAX_LIGHTS == 8
    assert MAX_PCF_RADIUS == _core.MAX_PCF_RADIUS == 4
    # The f32 constant reaches Python as the decimal it is written as, so
    # eye centres computed from it are unchanged (not 7.800000190734863).
    assert CORNEA_RADIUS_MM == _core.CORNEA_RADIUS_MM == 7.8
    assert _core.EYE_SHININESS == 2000.0


@pytest.mark.parametrize(
    ("fields", "arg", "kind"),
    [
        ({"pcf_radius": MAX_PCF_RADIUS + 1}, "pcf_radius", ValueError),
        ({"pcf_radius": 1.0}, "pcf_radius", TypeError),
        ({"doubling_passes": 9}, "doubling_passes", ValueError),
        ({"lighting": "flat"}, "lighting", ValueError),
        ({"shading": None}, "shading", TypeError),
        ({"readback": "now"}, "readback", ValueError),
        ({"cull_back_faces": "yes"}, "cull_back_faces", TypeError),
        ({"reuse_lights": "on"}, "reuse_lights", TypeError),
        ({"paper_doubling": "no"}, "paper_doubling", TypeError),
    ],
)
def test_each_field_is_checked_where_the_options_are_made(fields, arg, kind) -> None:
    with pytest.raises(fr.InputError) as info:
        fr.FrameOptions(**fields)
    assert isinstance(info.value, kind)
    assert str(info.value).startswith(f"{arg}:")


def test_keyword_options_are_resolved_over_the_given_options() -> None:
    base = fr.FrameOptions(shadows=False, readback="none")
    got = with_overrides(base, {"pcf_radius": 0, "lighting": "vertex"})
    assert got == dataclasses.replace(base, pcf_radius=0, lighting="vertex")
    assert with_overrides(None, {}) == fr.FrameOptions()
    with pytest.raises(TypeError, match="^cull:"):
        with_overrides(None, {"cull": True})


def _cli_options(*argv: str):
    args = build_parser().parse_args(list(argv))
    base = (
        BENCH_OPTIONS
        if args.command == "bench"
        else (preset(args.preset).options if getattr(args, "preset", None) else None)
    )
    return _frame_options(args, base)


def test_cli_flags_map_onto_frame_options() -> None:
    render = ["render", "asset", "--lights", "l.json", "-o", "o.png"]
    assert _cli_options(*render) == fr.FrameOptions()
    assert _cli_options(*render, "--no-shadows", "--no-eyes", "--pcf", "2") == fr.FrameOptions(
        shadows=False, eyes=False, pcf_radius=2
    )
    # A preset fixes lighting, shadows and PCF; eyes and shading still apply.
    fast = _cli_options(*render, "--preset", "fast", "--no-shadows", "--shading", "deferred")
    assert fast == dataclasses.replace(preset("fast").options, shading="deferred")
    assert _cli_options("bench") == BENCH_OPTIONS
    assert _cli_options("bench", "--shadows", "--pcf", "1", "--cull-back-faces") == (
        dataclasses.replace(BENCH_OPTIONS, shadows=True, pcf_radius=1, cull_back_faces=True)
    )
