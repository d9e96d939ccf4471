import json
from pathlib import Path
from darom.results.showcase import (fig_showcase, gif_showcase, play_showcase, showcase_policies, showcase_summary,
                                    table_episode)
figures = Path("figures")
shown, source = showcase_policies("laptop", "runs", "figures/laptop-episodes", difficulty="hard")
print("Showcase:", source)
played = play_showcase(shown, table_episode(0), difficulty="hard")
marked = fig_showcase(played, [figures / "fig_showcase_hard.png"])
print("GIF:", gif_showcase(played, figures / "episode_showcase_hard.gif"))
summary = showcase_summary(played, marked)
print(json.dumps({"episode": 0, "episode_seed": table_episode(0), **summary}, indent=1, default=str))
