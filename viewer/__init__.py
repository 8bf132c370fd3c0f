"""The Rerun episode browser (CONTRACT §6): one recording per episode, every stream on one time
line, laid out by a blueprint per source kind.

    from tactile_data.viewer import episodes_at, save
    save(episodes_at(Path("out")), Path("episodes.rrd"))
"""

from tactile_data.viewer.browse import NoEpisode, Selection, episodes_at, recording, save, show
from tactile_data.viewer.layout import blueprint
from tactile_data.viewer.record import application_id, log_episode, properties

__all__ = ["NoEpisode", "Selection", "application_id", "blueprint", "episodes_at", "log_episode", "properties",
           "recording", "save", "show"]
