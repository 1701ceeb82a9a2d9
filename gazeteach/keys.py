"""The blackboard's keys, one constant each: the leaves, the tree builders, the session runner,
the dashboard and the bag recorder name a key by its constant, never by its string
(tests/test_blackboard_keys.py finds any key written out as a string in those layers).

Who writes a key is what it registers (a leaf's ``WRITES``, checked against its docstring); the
one-line meaning of each is here.
"""

# the session, set up before the first tick (app/session.py, app/backends.py)
BACKEND = "/backend"  # gazeteach.ports.Backend: the ports and the optional capabilities
CONFIG_BACKEND = "/config/backend"  # "sim" | "ros": the flag that picks the backend
CONFIG_SESSION = "/config/session"  # gazeteach.config.SessionConfig
CONFIG_PRETRAINING = "/config/pretraining"  # the detector's pretrained weights (path), or None
SESSION_STORE = "/session/store"  # gazeteach.storage.Session: where everything is written
SESSION_RESULTS = "/session/results"  # the finished dialogues' records (one writer: Finish Object)
SESSION_RESUME = "/session/resume"  # what a resumed session starts from (app.session.resume_state)

# the running dialogue (one object), cleared by Begin Object
TEACH_RECORD = "/teach/record"  # its record: index, phases, attempts, class, frames, ...
TEACH_FAILURE = "/teach/failure"  # why the last thing failed: phase, reason (failures.Reason), message, retryable
TEACH_CALIBRATION = "/teach/calibration"  # the headset -> base_link calibration gazed under
TEACH_GAZE_FRAME = "/teach/gaze_frame"  # the body camera frame the gaze was mapped onto
TEACH_GAZE_LIVE = "/teach/gaze_live"  # the newest gaze samples, for the dashboard
TEACH_HEADSET_VIEW = "/teach/headset_view"  # the headset's scene camera image (proposals)
TEACH_FIXATIONS = "/teach/fixations"  # the fixations, with their points on the scene
TEACH_GAZE_POINTS = "/teach/gaze_points"  # the headset's gaze hit points (segment.method gaze)
TEACH_ESTIMATE = "/teach/estimate"  # the object's box (gazeteach.types.ObjectEstimate) shown to the person
TEACH_REJECTED = "/teach/rejected"  # the boxes the person rejected in this dialogue
TEACH_ANSWER = "/teach/answer"  # the person's confirm (True) or reject (False)
TEACH_RAW_NAME = "/teach/raw_name"  # the class name as the person gave it
TEACH_CLASS_NAME = "/teach/class_name"  # the validated class name
TEACH_PLAN = "/teach/plan"  # Plan Arc's ring and trajectories (gazeteach.arc.ArcPlan)
TEACH_OBJECT_DIR = "/teach/object_dir"  # where Record writes this object's frames
TEACH_FRAMES = "/teach/frames"  # how many frames Record kept
TEACH_LAST_VIEW = "/teach/last_view"  # the newest wrist frame, for the dashboard
TEACH_LABELS = "/teach/labels"  # Label's summary of the dataset's labels

# the detector and the learner beside the dialogue
DETECTOR_RESULT = "/detector/result"  # the newest trained model's metrics
DETECTOR_MODEL_PATH = "/detector/model_path"  # the newest trained model (path)
DETECTOR_PROGRESS = "/detector/progress"  # the running training: status and history
DETECTOR_PROTOTYPES = "/detector/prototypes"  # the newest prototype bank (path)
LEARNER_REQUESTS = "/learner/requests"  # the objects handed to the learner (indices), in order
LEARNER_STATE = "/learner/state"  # what the learner is doing, for the dashboard and Await Training
LEARNER_AWAITED = "/learner/awaited"  # Await Training's wait, for the report

# redetection (trees/redetect.py)
DETECT_DETECTIONS = "/detect/detections"  # the detector's boxes on the body frame
DETECT_NAMED = "/detect/named"  # the detection that holds the fixations

# what Begin Object clears for the next object: every key of the running dialogue but its record
DIALOGUE = tuple(v for k, v in dict(globals()).items() if k.startswith("TEACH_") and v != TEACH_RECORD)
# ... and what each starts as (None unless named here)
DIALOGUE_START = {TEACH_REJECTED: (), TEACH_FIXATIONS: ()}

ALL = tuple(v for k, v in dict(globals()).items() if k.isupper() and isinstance(v, str) and v.startswith("/"))
