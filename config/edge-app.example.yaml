# edge-app configuration (validated at start; check with: edge-app config check FILE).
# Every key is optional; the values shown are the defaults unless marked "example".

source:
  uri: "replay:"          # replay:PATH.mcap ("replay:" alone = shipped sample), openni2:[SERIAL], oak:[MXID], dataset:DIR[#ID]
  realtime: false         # replay: pace frames to their recorded timestamps
  loop: false             # replay: start again at the end
  speed: 1.0              # replay with realtime: playback rate (2 = twice the recorded pace)
  queue_size: 4           # capture → processing queue; when full the oldest frame is dropped (counted)

models:
  recogniser: recogniser_everyday   # a name in models/manifest.json, or a path to a .npz model
  detector: null          # ONNX object detector (edge_app/detection), when available
  pose: null              # pose model for tracking (edge_app/pose), when available

calibration: null         # per-device calibration file (calibration/), e.g. /var/lib/edge-app/calibration/SERIAL.yaml

tracking:
  enabled: auto           # auto | on | off. auto: only if the model loads (health note otherwise); on: refuse to start without it
  threads: 1              # ONNX Runtime threads for the pose model (frames with recorded skeletons skip it)
detection:
  enabled: auto           # auto | on | off
  rate_hz: 10.0           # run the detector at most this often (it may not keep up with every frame)
  classes: [cup, bottle, wine glass, bowl, refrigerator]
  min_score: 0.4          # 0..1
  threads: 1              # ONNX Runtime threads; the detector runs on its own thread beside the loop
  regions: hands          # hands: crops around each tracked hand (small held objects become big enough); full: whole frame
  hand_min_score: 0.15    # 0..1, threshold inside a hand crop (a cup in a hand is likelier than a cup anywhere)
contact:
  enabled: auto           # auto | on | off
  distance_m: 0.10        # hand joint to object extent
  min_duration_s: 0.3

recognition:
  # auto: the decoding spotter when the model carries a stream model (each frame scored once,
  # the stream cut into actions by an online semi-Markov decoder), else the proposal spotter
  # when it carries a proposal scorer, else frame voting; or name one of them
  spotter: auto
  decoder_lag_s: null     # decoding: seconds after an action's end before it is reported (null: the model's, 0.4 s for the shipped one)
  # The proposal spotter (multi-scale windows scored as whole actions, trained on continuous
  # recordings): an action is reported wait_s after its end.
  wait_s: 1.0             # seconds (chosen by inner LOSO F1 on UTKinect: 1.0 beat 0.3); less is faster, misses more
  proposal_stride_s: 0.25 # each window length is searched this often
  blas_threads: 1         # OpenBLAS threads for the searches; recognition runs on its own thread, 1 leaves the other core to tracking
  # Models without a proposal scorer use frame voting over rolling windows:
  stride_s: 0.5           # classify the rolling windows this often
  min_confidence: 0.3     # 0..1, relative margin between the two best classes a window needs to vote
  min_votes: 1.2          # summed window confidence a frame needs to get a label (else background)

events:
  console: true           # human-readable lines on stdout
  heartbeat_s: 30.0       # health event every N seconds (sensor state, fps, drops, model versions)
  jsonl:                  # example; omit for none. --events PATH overrides path
    path: /var/log/edge-app/events.jsonl   # "-" = stdout
    max_bytes: 52428800   # rotate to events.jsonl.1 ... at this size
    keep: 5
  mqtt:                   # example; omit for none
    host: localhost
    port: 1883
    topic_prefix: edge-app            # topics: PREFIX/CLIENT/events/TYPE, PREFIX/CLIENT/status (retained online/offline)
    client_id: robot-1
    username: null
    password: null                    # or password_file (not both)
    password_file: null
    tls: null                         # e.g. {ca_file: /etc/ssl/certs/ca.pem, cert_file: null, key_file: null, insecure: false}
    keepalive_s: 30
    outbox: /var/lib/edge-app/mqtt-outbox.sqlite   # events wait here while the broker is away
    drain_timeout_s: 5.0              # at shutdown, wait this long for the outbox to empty (also while reconnecting)

monitor:                  # example rules; omit the section for none
  state_file: /var/lib/edge-app/monitor-state.json   # survives restarts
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
