"""Run inside GIMP 3 (full GIMP on a virtual display) by bench_gimp_preview.py: open the
filter's dialog on the bench photo, wait for the first preview, then change options as a
user would (keys pressed with xdotool) and let the plug-in's preview records say how long
each preview took after the change.  Writes $VITRAIL_TEST_OUT/preview.json.
"""

import json
import os
import subprocess
import sys

sys.path.insert(0, os.environ["VITRAIL_PLUGIN_DIR"])
import gi  # noqa: E402
from vitrail_gimp import arguments, layout  # noqa: E402

gi.require_version("Gimp", "3.0")
from gi.repository import Gimp, Gio  # noqa: E402

import vitrail  # noqa: E402

OUT = os.environ["VITRAIL_TEST_OUT"]
LOG = os.environ["VITRAIL_PREVIEW_LOG"]
ARGS = arguments.engine_arguments(vitrail.SCHEMA) + arguments.HOST_ARGUMENTS
ORDER = layout.mnemonic_order(ARGS)


def key(name):
    return arguments.mnemonic_key(ARGS, name, ORDER)


def wait(field, value, kind):
    """Shell: wait until a preview of ``kind`` drawn with ``field`` = ``value`` exists."""
    return (
        f"for i in $(seq 1800); do grep -l '\"{field}\": {value}' {LOG}/*.json 2>/dev/null "
        f'| xargs -r grep -l \'"kind": "{kind}"\' | grep -q . && break; sleep 0.1; done; '
    )


def change(name, value):
    return (
        f"xdotool key alt+{key(name)}; sleep 0.3; xdotool key ctrl+a; "
        f"xdotool type {value}; xdotool key Tab; "
    )


image = Gimp.file_load(Gimp.RunMode.NONINTERACTIVE, Gio.File.new_for_path(os.environ["PHOTO"]))
display = Gimp.Display.new(image)
steps = (
    "w=$(timeout 120 xdotool search --sync --onlyvisible --name '^Stained Glass' "
    "| head -n 1) || exit 3; xdotool mousemove 1279 1023; xdotool windowfocus --sync $w; "
    + wait("cell_size_asked", "20.0", "optimised")
    + "sleep 1; "
    + change("cell-size", 24)
    + wait("cell_size_asked", "24.0", "optimised")
    + "sleep 1; "
    + change("lead-width", 3)
    + wait("lead_width_asked", "3.0", "redrawn")
    + "sleep 1; "
    + change("cell-size", 16)
    + wait("cell_size_asked", "16.0", "optimised")
    + "sleep 1; xdotool key Escape; exit 0"
)
clicker = subprocess.Popen(["sh", "-c", steps], start_new_session=True)
proc = Gimp.get_pdb().lookup_procedure("plug-in-vitrail-stained-glass")
config = proc.create_config()
config.set_property("run-mode", Gimp.RunMode.INTERACTIVE)
config.set_property("image", image)
config.set_core_object_array("drawables", image.get_layers())
proc.run(config)
clicker.wait(timeout=60)
records = []
for name in sorted(os.listdir(LOG)):
    if name.endswith(".json"):
        with open(os.path.join(LOG, name)) as f:
            record = json.load(f)
        record.pop("sites", None)
        records.append(record)
with open(os.path.join(OUT, "preview.json"), "w") as f:
    json.dump({"records": records, "width": image.get_width(), "height": image.get_height()}, f)
