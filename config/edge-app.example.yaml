# edge-app configuration (validated at start; check with: edge-app config check FILE).
# Every key is optional; the values shown are the defaults unless marked "example".
# Relative paths are taken from the working folder: the service runs in /var/lib/edge-app (the
# unit's WorkingDirectory and StateDirectory), so its state and events stay there. A folder the
# app has to create for a file is named in a log line.
# auto | on | off options: on and off may be written bare (YAML reads them as true/false, which
# these options take as on/off).

source:
  uri: "replay:"          # replay:PATH.mcap ("replay:" alone = shipped sample), openni2:[SERIAL], oak:[MXID], dataset:DIR[#ID]
  realtime: false         # replay: pace frames to their recorded timestamps
  loop: false             # replay: start again at the end
  speed: 1.0              # replay with realtime: playback rate (2 = twice the recorded pace)
  queue_size: 4           # capture → processing queue; when full the oldest frame is dropped (counted)
  depth_registered: auto  # openni2: depth registered to color? auto: the device (or the .oni recording) says; on/off: override

models:
  recogniser: recogniser_everyday   # a name in models/manifest.json, or a path to a .npz model
  detector: null          # ONNX object detector (edge_app/detection), when available
  pose: null              # pose model for tracking (edge_app/pose), when available

calibration: null         # example: /etc/edge-app/calibration/SERIAL.json, the JSON file 'edge-calibrate --out /etc/edge-app/calibration/{serial}.json' writes for the camera SERIAL (calibration/README.md)

# One thread budget for the whole process, checked together at start. The loop has four threads
# of its own that compute (capture, processing = tracking + contact, the detection worker,
# recognition); a pool of n threads adds n - 1 beside the thread that calls it. Pool threads beyond
# the loop's four are refused unless `cores` leaves room for them: on the robot's two cores every
# pool stays at 1 (measured: pools at 2 cost more CPU per frame and dropped more frames, see
# benchmarks/RESULTS.md, runtime section). The older keys tracking.threads, detection.threads and
# recognition.blas_threads still set pose, detector and blas (a health note says so).
threads:
  cores: null             # CPU cores the process may keep busy; null: the CPUs it may run on (its affinity)
  pose: 1                 # ONNX Runtime intra-op threads of the pose model (on the processing thread)
  detector: 1             # ONNX Runtime intra-op threads of the object detector (on the detection thread)
  blas: 1                 # OpenBLAS threads (threadpoolctl) of recognition's window searches
  opencv: 1               # cv2.setNumThreads: resize, warps, colour conversion

tracking:
  enabled: auto           # auto | on | off. auto: only if the model loads (health note otherwise); on: refuse to start without it
  still_change: 3.0       # grey levels: while no 8x8 cell of the pose model's input changes by more, its keypoints are reused (each frame is still lifted with its own depth); 0: run the model on every frame
  still_max_age_s: 0.5    # run the pose model at least this often, still or not
detection:
  enabled: auto           # auto | on | off
  rate_hz: 10.0           # run the detector at most this often (it may not keep up with every frame)
  classes: [cup, bottle, wine glass, bowl, refrigerator]
  min_score: 0.4          # 0..1
  regions: hands          # hands: crops around each tracked hand (small held objects become big enough); full: whole frame
  hand_min_score: 0.15    # 0..1, threshold inside a hand crop (a cup in a hand is likelier than a cup anywhere)
  hand_input_px: 256      # detector input side for a hand crop (multiple of 32; null: the model's 416): ~2.5x less work than 416
  idle_rate_hz: null      # e.g. 3.0: this rate while no wrist is within near_m of an object the detector found, rate_hz near one (null: always rate_hz)
  near_m: 0.3             # wrist-to-object distance that counts as near (with idle_rate_hz)
contact:
  enabled: auto           # auto | on | off
  distance_m: 0.10        # hand joint to object extent
  min_duration_s: 0.3

recognition:
  # the spotter of object-free actions: 'auto' (the one the model file carries) or 'decoding'
  # (each frame scored once against the model's frame pools, the stream cut into actions by an
  # online semi-Markov decoder; the model file carries its model part, trained on continuous
  # recordings or, for a model of segments only, on synthetic streams chained from its
  # segments). Its settings sit in the block of its name.
  spotter: auto
  decoding:
    lag_s: null           # seconds after an action's end before it is reported (null: the model's, 0.4 s for the shipped one)
  # 'calibration': with a calibration file, skeletons are turned into the view of a level camera
  # at the same place (the camera's pitch and roll from T_base_camera removed, the person's own
  # lean kept) before recognition, as the models were trained on level cameras; 'off': as seen
  level: calibration

events:
  console: true           # human-readable lines on stdout
  heartbeat_s: 30.0       # health event every N seconds (sensor state, fps, drops, model versions)
  jsonl:                  # example; omit for none. --events PATH overrides path
    path: events.jsonl    # "-" = stdout; /var/log/edge-app/events.jsonl keeps them beside the logs (the unit's LogsDirectory)
    max_bytes: 52428800   # rotate to events.jsonl.1 ... at this size
    keep: 5
  mqtt:                   # example; omit for none
    host: localhost
    port: 1883
    topic_prefix: edge-app            # topics: PREFIX/ROBOT/events/TYPE, PREFIX/ROBOT/status (retained online/offline)
    robot_id: robot-1                 # ROBOT in the topics (README, Fleet); null: client_id if set, else the host name
    client_id: null                   # MQTT client id; null: edge-app-ROBOT
    username: null
    password: null                    # or password_file (not both)
    password_file: null
    tls: null                         # e.g. {ca_file: /etc/ssl/certs/ca.pem, cert_file: null, key_file: null, insecure: false}
    keepalive_s: 30
    outbox: mqtt-outbox.sqlite        # events wait here while the broker is away
    drain_timeout_s: 5.0              # at shutdown, wait this long for the outbox to empty (also while reconnecting)

monitor:                  # example rules; omit the section for none
  state_file: monitor-state.json   # rule state of the live source, survives restarts (null: none); a replay starts fresh unless given --monitor-state FILE
  # match / then: an action of models.recogniser (the shipped model: bend, carry, clap, drink,
  # phone_call, pick_up, pull, push, read_watch, sit_down, stand_up, take_umbrella,
  # tie_shoelace, walk, wave), or TYPE:OBJECT with TYPE one of action, contact_start,
  # contact_end, object_seen, alert and OBJECT a detection.classes name or a zone / tagged
  # object of the calibration file (alert:RULE: another rule's alert). `edge-app config check`
  # refuses a rule on a label this config can never produce.
  rules:
    - name: fridge_left_open
      kind: counterpart               # counterpart | absent | trend
      match: contact_start:refrigerator   # an action label, or TYPE:OBJECT
      then: contact_end:refrigerator
      within_s: 120
    - name: no_drink                  # dehydration
      kind: absent
      match: drink
      within_s: 10800                 # 3 hours
      between: ["08:00", "21:00"]     # only inside this daily window
    - name: not_up_in_the_morning     # no walking all morning
      kind: absent
      match: walk
      within_s: 10800
      between: ["07:00", "11:00"]
    - name: fridge_visits_up          # going back to the fridge again and again (forgot eating?)
      kind: trend
      match: contact_start:refrigerator
      measure: count                  # count | duration
      factor: 1.5                     # today vs the mean of the previous days
      days: 7
    - name: restless_walking          # pacing: much more time walking than usual
      kind: trend
      match: walk
      measure: duration
      factor: 1.5
      days: 7
    # With a calibration file whose tagged objects or zones include pill_box:
    # - name: pill_not_taken
    #   kind: absent
    #   match: contact_start:pill_box
    #   within_s: 14400
    #   between: ["08:00", "12:00"]

live:
  enabled: false          # or --live
  host: 127.0.0.1         # loopback only unless you mean otherwise
  port: 8765
  images: false           # privacy: camera images are never sent unless true
