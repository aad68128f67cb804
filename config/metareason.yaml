# Parameters of the two nodes (ros2 run ... --ros-args --params-file this file, or the launch
# file). Every value here is the node's default; ranges and meanings: `ros2 param describe`.
# "/**/node": a section that also reaches the node under a namespace (launch namespace:=robot1)
/**/planner_node:
  ros__parameters:
    planner: RRTstar              # RRTstar InformedRRTstar SORRTstar PRMstar LazyPRMstar BITstar ABITstar AITstar EITstar
    planner_params: ""            # OMPL parameters, e.g. "range=100 goal_bias=0.05" (RRT* family default range = 0.2 x the map's larger side)
    running_time: 1.0             # s of phase 2 (after the first solution; shipped models: 1 s, and 5 s in models/budgets/5s)
    steps: 200                    # decision steps T (T + 1 profile samples)
    guide: auto                   # sampling near the relaxed 2D route: auto (on beyond 512 x 512 cells) | on | off (YAML booleans)
    phase1_time: 5.0              # s allowed to find a first solution
    instances: 1                  # planner instances per request, a process each (read-only; > 1 needs clock: wall)
    planner_plugins: [GridBased]  # Nav2's planner ids answered as planner_id (read-only); per id:
    # GridBased:                  #   <id>.plugin: an OMPL planner (empty: `planner`)
    #   plugin: RRTstar           #   <id>.planner_params: its OMPL parameters
    #   planner_params: "range=5"
    goal_tolerance: 0.0           # OMPL SE(2) distance (m + 0.5 rad) before the last stretch to the exact goal; 0 = min(1, 2 map cells)
    path_resolution: 0.0          # m between consecutive path poses; 0 = the map's resolution
    clock: wall                   # wall (steady clock) or work (repeatable with a seed)
    seed: -1                      # OMPL seed; -1 = not seeded
    map_wait_time: 30.0           # s a request waits for the first map to be built
    global_frame: map             # Nav2's names: the frame of plans (= frame_id) ...
    robot_base_frame: base_link   # ... the robot's frame in TF (start of use_start false) ...
    transform_tolerance: 0.3      # ... and how long (s) a TF lookup waits for a transform (no age limit, as Nav2)
    timing_log: ""                # JSON lines of step timings per episode (benchmarking)
    # start: [x, y, yaw]          # start for goal_pose requests before any initialpose

/**/metareasoner_node:
  ros__parameters:
    policy: auto                  # auto (dos, model_based, mlp, best_fixed_time, fixed_time: the first with a file not below fixed time at w) | a method | fraction none
    w: 0.8                        # U = w q - (1 - w) t
    model_dir: ""                 # "" = the installed share/metareason_ros/models
    model_file: ""                # optional: a policy model file to load (checked at start-up)
    planner: RRTstar              # planner whose models are loaded at start-up
    normaliser: auto              # auto (cnn if models/normaliser/cnn.pt, else geodesic) | cnn cnn_net footprint_geodesic geodesic straight_line
    levels: 30                    # Q
    stop_fraction: 0.3            # the built-in 'fraction' policy's stop point

# Both nodes. Keep this section last: `--ros-args -p` values join the file's wildcard section,
# and a section later in the file wins over an earlier one (rcl applies them in order), so with
# it last a command-line -p still overrides the node sections above (and a footprint given in a
# node section would lose to this one: set it here).
/**:
  ros__parameters:
    # read-only, Nav2's lifecycle keys: true configures + activates at start-up (standalone: the
    # demo, the launch file without managed:=true); false (Nav2's default) waits for a manager
    autostart_node: false
    bond_heartbeat_period: 0.1    # read-only: s between bond heartbeats to the manager; <= 0: no bond
    # read-only: the robot's footprint [x0, y0, x1, y1, ...] in metres, robot frame, every value
    # a float (the paper's L shape): the planner plans for it, the normaliser predicts its optimum
    # (or Nav2's string "[[x0, y0], [x1, y1], ...]"; footprint: "[]" with robot_radius: R for a
    # round robot); footprint_padding grows it on every side, as Nav2's
    footprint: [-6.0, -6.0, 34.0, -6.0, 34.0, 6.0, 6.0, 6.0, 6.0, 22.0, -6.0, 22.0]
    robot_radius: 0.0             # read-only: > 0 for a round robot (then footprint "[]")
    footprint_padding: 0.0        # read-only: metres added around the footprint
    message_format: auto          # read-only: typed (metareason_msgs) | arrays (Float64MultiArray) | auto
    # the map input (map or map_image): the planner plans on it, the normaliser predicts on it
    frame_id: map                 # read-only: frame of maps, requests and paths
    map_kind: occupancy           # read-only: occupancy (map_server) | costmap (Nav2's global costmap: lethal = obstacle)
    unknown_is_occupied: true     # occupancy: -1 cells are obstacles
    occupied_threshold: 65        # occupancy: OccupancyGrid values >= this are obstacles
    allow_unknown: true           # costmap: -1 cells are free (Nav2's allow_unknown)
    map_subscribe_transient_local: true   # read-only: as map_server and Nav2's costmap publish; false for a volatile publisher
    map_image:                    # for occupancy images on map_image (as a map_server YAML)
      resolution: 0.05
      origin: [0.0, 0.0, 0.0]
      negate: 0
      occupied_thresh: 0.65
      free_thresh: 0.196
      mode: trinary
