"""rmw_zenoh's wire form, as pure functions (no I/O): what a process needs to publish or read ROS 2
messages on a Zenoh session as rmw_zenoh nodes do, without ROS 2 installed. It stands alone as
``hal`` does (the standard library, numpy and xxhash; nothing of amsipd), so that amsipd's
publisher (:mod:`amsipd.ros2`) and a driver can both import it.

- :mod:`.typehash`: REP-2011 type descriptions, RIHS01 hashes, DDS type names;
- :mod:`.graph`: names, data key expressions, QoS strings, liveliness tokens;
- :mod:`.attachment`: entity GIDs and the attachment every sample carries;
- :mod:`.cdr`: CDR of the messages used, written (``sensor_msgs/msg/JointState``,
  ``geometry_msgs/msg/PoseStamped``, ``std_msgs/msg/Float64MultiArray``, ``std_msgs/msg/String``,
  ``nav_msgs/msg/Path``) and read (``JointState``, ``Float64MultiArray``, ``String``, ``Path``).

Each module cites where rmw_zenoh fixes what it writes (rmw_zenoh_cpp 0.2.10, the Jazzy
release; the same in 0.12.0, Rolling, for messages without ``rosidl::Buffer`` fields).
"""

from .attachment import (ATTACHMENT_SIZE, GID_SIZE, AttachmentWriter, decode_attachment,  # noqa: F401
                         encode_attachment, entity_gid, gid_from_xxh3_128)
from .cdr import (CDR_LE_HEADER, CdrError, Float64MultiArrayWriter, cdr_float64_multi_array,  # noqa: F401
                  cdr_joint_state, cdr_path, cdr_pose_stamped, cdr_string, planar_orientation,
                  read_float64_multi_array, read_joint_state, read_path, read_string)
from .graph import (ADMIN_SPACE, CLIENT, DURABILITY_TRANSIENT_LOCAL, DURABILITY_VOLATILE,  # noqa: F401
                    DURATION_INFINITE, HISTORY_KEEP_ALL, HISTORY_KEEP_LAST, LIVELINESS_AUTOMATIC,
                    NODE, PUBLISHER, RELIABILITY_BEST_EFFORT, RELIABILITY_RELIABLE,
                    RMW_ZENOH_DEFAULT_QOS, SERVICE, SUBSCRIPTION, NodeInfo, Qos, entity_token,
                    is_ros_token, mangle, node_token, qos_keyexpr, ros_token, topic_keyexpr)
from .typehash import (FIELD_DOUBLE, FIELD_INT32, FIELD_NESTED, FIELD_STRING, FIELD_UINT32,  # noqa: F401
                       FLOAT64_MULTI_ARRAY, HEADER, JOINT_STATE, MULTI_ARRAY_DIMENSION,
                       MULTI_ARRAY_LAYOUT, PATH, POINT, POSE, POSE_STAMPED, QUATERNION, STRING, TIME,
                       TYPE_FIELDS, UNBOUNDED_SEQUENCE, dds_type_name, rihs01, type_description)
