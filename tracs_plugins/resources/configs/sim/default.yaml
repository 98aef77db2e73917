# tracs sim generate --config configs/sim/default.yaml --out data/sim --num-scenarios 1000
# Every key is optional; values here are the library defaults (see docs/sim.md).
num_scenarios: 1000
seed: 0
scenarios_per_episode: 100     # windows cut from one simulation (one network + demand)
splits: {train: 0.8, val: 0.1, test: 0.1}   # whole episodes go to one split
workers: 0                     # parallel episodes; 0 = one per CPU core
city_name: sumo
writer: fast                   # fast | av2 (same table; av2 = av2's serializer, ~50x slower)
network:
  kinds: [grid, spider, rand]  # netgenerate topologies, cycled per episode
  net_file: null               # or a SUMO .net.xml to simulate on instead
  lanes: [1, 2, 2, 3]          # general lanes per direction, drawn per street
  speed_limits_kmh: [30, 40, 50]
  sidewalk_fraction: 1.0
  bike_lane_fraction: 0.6
  bus_lane_fraction: 0.5
  solid_line_fraction: 0.25    # multi-lane streets where lane changes are banned (solid lines)
  traffic_light_fraction: 0.6
  midblock_crossing_fraction: 0.5  # straight streets with sidewalks >= midblock_min_length_m that get an
  midblock_min_length_m: 60        # unmarked mid-block crossing (only jaywalking_midblock pedestrians use it)
  junction_radius_m: 10          # junction corner (curb) radius; SUMO's default is 4 m
  internal_link_detail: 100      # points per junction-internal lane curve; SUMO's default is 5
  turn_lateral_accel_ms2: 2.0    # turn speed sqrt(a * r) inside junctions; SUMO's default is 5.5
demand:
  agents_per_minute: 150
  mix: {vehicle: 0.34, bus: 0.12, cyclist: 0.16, motorcyclist: 0.13, pedestrian: 0.25}
  duration_s: 180
  warmup_s: 40
  lane_change_duration_s: 3.0  # continuous lane changes; 0 = SUMO's default jump within one step
violations:                    # share of the applicable agents; each agent breaks at most one rule
  speeding: 0.1                # vehicles, motorcyclists
  speeding_factor: 1.3
  bus_lane: 0.1                # vehicles, motorcyclists
  red_light: 0.05              # vehicles, motorcyclists, cyclists
  cyclist_off_bike_lane: 0.15  # cyclists
  jaywalking: 0.15             # pedestrians: cross at red at signalled crossings
  jaywalking_midblock: 0.1     # pedestrians: cross away from marked crossings
  pedestrian_speeding: 0.05    # pedestrians: jog (~2.5 m/s) above 5 km/h (compliant ones stay below)
window:
  history_steps: 50
  future_steps: 60
  dt: 0.1
  focal_mix: {vehicle: 1, bus: 1, cyclist: 1, motorcyclist: 1, pedestrian: 1}
  track_radius_m: 80
  scored_radius_m: 30
  fragment_max_steps: 30
  map_margin_m: 40
  map_around: focal            # map crop around: focal (AV2-like local map) | tracks (every track, larger)
  min_focal_path_m: 2.0
  max_windows_per_agent: 2
