"""The Rerun episode browser (CONTRACT §6): one recording per episode, every stream on one time
line, laid out by a blueprint per source kind.

    from tactile_data.viewer import episodes_at, save
    save(episodes_at(Path("out")), Path("episodes.rrd"))
"""

import os

# Rerun's SDK sets up its Rust logging when first imported: without this its log lines (a viewer
# that cannot be reached, retries, flushes) reach our stderr. RUST_LOG set by the user wins.
os.environ.setdefault("RUST_LOG", "off")

from tactile_data.viewer.browse import NoEpisode, Selection, episodes_at, recording, save, show  # noqa: E402
from tactile_data.viewer.layout import blueprint  # noqa: E402
from tactile_data.viewer.record import application_id, log_episode, properties  # noqa: E402

__all__ = ["NoEpisode", "Selection", "application_id", "blueprint", "episodes_at", "log_episode", "properties",
           "recording", "save", "show"]
