"""Teams of robots sharing one spatial–semantic belief (docs/team.md).

`TeamAgent` holds the team's beliefs under a sharing mode (``team.sharing``: full, none,
periodic:M), plans with sequential greedy or independent EIG (`planning.coordinated`) and
acts on `env.team.TeamSearchEnv`; `run_team_episode` is the episode loop (a one-robot team
runs the single-robot `episode.run_episode`).
"""

from vlmsearch.team.agent import TeamAgent
from vlmsearch.team.episode import TeamEpisodeResult, run_team_episode
from vlmsearch.team.sharing import Brain, Evidence

__all__ = ["Brain", "Evidence", "TeamAgent", "TeamEpisodeResult", "run_team_episode"]
