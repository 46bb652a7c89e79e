"""The solver configuration: one table, one direction (code < scene < command line)."""
import pytest
from petsc4py import PETSc

from ngfpetsc import config
from ngfpetsc.scene import SCHEMA


def test_precedence_code_then_scene_then_command_line():
    opts = PETSc.Options()
    assert config.read({}).max_it == SCHEMA["solver"]["max_it"][1]       # the scene default
    assert config.read({"max_it": 17}).max_it == 17                       # the scene's value
    opts.setValue("ngf_max_it", "23")
    try:
        assert config.read({"max_it": 17}).max_it == 23                   # the command line
    finally:
        opts.delValue("ngf_max_it")
    assert config.read({}).ptc_power == 2.0 and config.read({}).ptc_dtau0 is None


def test_a_value_outside_the_choices_names_the_option():
    opts = PETSc.Options()
    opts.setValue("ngf_linesearch", "armijo")
    try:
        with pytest.raises(config.OptionError, match="-ngf_linesearch: 'armijo'"):
            config.read({})
    finally:
        opts.delValue("ngf_linesearch")


def test_help_shows_the_defaults_the_code_uses():
    # -help is printed from the same table that read() fills the configuration from
    cfg = config.read({})
    text = config.help_text()
    for o in config.OPTIONS:
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"-ngf_{o.name} "))
        value = getattr(cfg, o.name)
        if o.shown_default is None:
            shown = line.split("<", 1)[1].split(">", 1)[0]
            expect = {True: "1", False: "0"}.get(value, f"{value:g}" if isinstance(value, float)
                                                  else str(value))
            assert shown == expect or shown.endswith(f"(default {value})"), (line, value)
