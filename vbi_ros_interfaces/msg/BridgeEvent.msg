# A bridge entry or exit of the front axle (vbi_ros.detector.events.BridgeEvent; the JSON line
# on bridge_events carries the same fields). NaN = not known.

string schema                      # event schema id of the JSON line
string vehicle_id
string bridge_id
string event                       # "entry" or "exit"
builtin_interfaces/Time stamp      # when the front axle was at the bridge end (sensor clock)
string event_id                    # stable id: duplicates share it
string pass_id                     # shared by the entry and the exit of one pass
float64 odom_m                     # odometer at the event, m
float64 latitude                   # WGS 84, degrees
float64 longitude                  # WGS 84, degrees
float64 score                      # alignment score in [0, 1] (higher = surer)
string method                      # what decided the alignment
float64 gps_offset_m               # GPS along-road error measured by the alignment, m
float64 speed_mps                  # vehicle speed at the event, m/s
string ends_source                 # "surveyed" or "estimated:<method>"
float64 peak_frequency_hz          # exit events: first bridge frequency of the pass (NaN if none)
