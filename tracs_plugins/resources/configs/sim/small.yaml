# A quick dataset for demos and smoke tests: 200 scenarios from 5 episodes (~20 s of CPU on 2 cores).
num_scenarios: 200
seed: 0
scenarios_per_episode: 70
demand:
  agents_per_minute: 150
  duration_s: 120
  warmup_s: 30
