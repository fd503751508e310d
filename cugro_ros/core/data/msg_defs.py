"""The ROS message definitions a dataset file carries, so that the core needs no ROS install.

A rosbag2-compatible MCAP schema (encoding `ros2msg`) holds the full `.msg` text of the type,
then for each nested type a line of 80 `=`, a line `MSG: pkg/Type` and that type's text, in the
order rosbag2's `LocalMessageDefinitionSource` writes them. The texts and RIHS01 type hashes
below are copied from the std_msgs (Jazzy) share directory; test/test_mcap_format.py checks
them against the installed `.msg`/`.json` files.
"""

from __future__ import annotations

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
STRING = "std_msgs/msg/String"

_SEPARATOR = "=" * 80

# Verbatim `.msg` files of std_msgs (Jazzy).
MSG_TEXT: dict[str, str] = {
    "std_msgs/msg/Float64MultiArray": (
        '# This was originally provided as an example message.\n'
        '# It is deprecated as of Foxy\n'
        '# It is recommended to create your own semantically meaningful message.\n'
        '# However if you would like to continue using this please use the equivalent in example_msgs.\n'
        '\n'
        '# Please look at the MultiArrayLayout message definition for\n'
        '# documentation on all multiarrays.\n'
        '\n'
        'MultiArrayLayout  layout        # specification of data layout\n'
        'float64[]         data          # array of data\n'
    ),
    "std_msgs/msg/MultiArrayLayout": (
        '# This was originally provided as an example message.\n'
        '# It is deprecated as of Foxy\n'
        '# It is recommended to create your own semantically meaningful message.\n'
        '# However if you would like to continue using this please use the equivalent in example_msgs.\n'
        '\n'
        '# The multiarray declares a generic multi-dimensional array of a\n'
        '# particular data type.  Dimensions are ordered from outer most\n'
        '# to inner most.\n'
        '#\n'
        '# Accessors should ALWAYS be written in terms of dimension stride\n'
        '# and specified outer-most dimension first.\n'
        '#\n'
        '# multiarray(i,j,k) = data[data_offset + dim_stride[1]*i + dim_stride[2]*j + k]\n'
        '#\n'
        '# A standard, 3-channel 640x480 image with interleaved color channels\n'
        '# would be specified as:\n'
        '#\n'
        '# dim[0].label  = "height"\n'
        '# dim[0].size   = 480\n'
        '# dim[0].stride = 3*640*480 = 921600  (note dim[0] stride is just size of image)\n'
        '# dim[1].label  = "width"\n'
        '# dim[1].size   = 640\n'
        '# dim[1].stride = 3*640 = 1920\n'
        '# dim[2].label  = "channel"\n'
        '# dim[2].size   = 3\n'
        '# dim[2].stride = 3\n'
        '#\n'
        '# multiarray(i,j,k) refers to the ith row, jth column, and kth channel.\n'
        '\n'
        'MultiArrayDimension[] dim # Array of dimension properties\n'
        'uint32 data_offset        # padding bytes at front of data\n'
    ),
    "std_msgs/msg/MultiArrayDimension": (
        '# This was originally provided as an example message.\n'
        '# It is deprecated as of Foxy\n'
        '# It is recommended to create your own semantically meaningful message.\n'
        '# However if you would like to continue using this please use the equivalent in example_msgs.\n'
        '\n'
        'string label   # label of given dimension\n'
        'uint32 size    # size of given dimension (in type units)\n'
        'uint32 stride  # stride of given dimension\n'
    ),
    "std_msgs/msg/String": (
        '# This was originally provided as an example message.\n'
        '# It is deprecated as of Foxy\n'
        '# It is recommended to create your own semantically meaningful message.\n'
        '# However if you would like to continue using this please use the equivalent in example_msgs.\n'
        '\n'
        'string data\n'
    ),
}

# The RIHS01 hashes rosidl generates (std_msgs/msg/<Type>.json, "type_hashes").
TYPE_HASH: dict[str, str] = {
    FLOAT64_MULTI_ARRAY: "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
    STRING: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
}

# Nested types, depth first, as rosbag2 appends them.
_DEPENDENCIES: dict[str, tuple[str, ...]] = {
    FLOAT64_MULTI_ARRAY: ("std_msgs/msg/MultiArrayLayout",),
    "std_msgs/msg/MultiArrayLayout": ("std_msgs/msg/MultiArrayDimension",),
    "std_msgs/msg/MultiArrayDimension": (),
    STRING: (),
}


def short_name(type_name: str) -> str:
    """'std_msgs/msg/String' -> 'std_msgs/String' (the form used after 'MSG: ')."""
    package, _, name = type_name.split("/")
    return f"{package}/{name}"


def schema_text(type_name: str) -> str:
    """The `ros2msg` schema data for `type_name`: its text, then each nested type's."""
    if type_name not in MSG_TEXT:
        raise KeyError(f"no message definition for {type_name}; known: {sorted(TYPE_HASH)}")
    seen: set[str] = set()

    def append(name: str) -> str:
        out = MSG_TEXT[name]
        for dep in _DEPENDENCIES[name]:
            if dep not in seen:
                seen.add(dep)
                out += f"\n{_SEPARATOR}\nMSG: {short_name(dep)}\n" + append(dep)
        return out

    return append(type_name)
