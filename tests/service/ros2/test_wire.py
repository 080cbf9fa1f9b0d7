"""rmw_zenoh's wire format (service.ros2.wire) against the examples of rmw_zenoh's design document."""

import pytest

from service.ros2 import wire

STRING = "std_msgs/msg/String"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"


def test_data_keys_are_the_design_documents_examples():
    assert wire.data_key(0, "/chatter", STRING, STRING_HASH) == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert (wire.data_key(0, "/robot1/chatter", STRING, STRING_HASH)
            == f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}")
    assert (wire.data_key(2, "/add_two_ints", "example_interfaces/srv/AddTwoInts", ADD_TWO_INTS_HASH)
            == f"2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/{ADD_TWO_INTS_HASH}")


def test_liveliness_tokens_are_the_design_documents_examples():
    zid = "aac3178e146ba6f1fc6e6a4085e77f21"
    assert wire.node_token(2, zid, 0, "/", "listener") == f"@ros2_lv/2/{zid}/0/0/NN/%/%/listener"
    assert (wire.entity_token(2, zid, 0, 10, wire.SUBSCRIPTION, "/", "listener", "/chatter", STRING, STRING_HASH,
                              wire.QoS(depth=10))
            == f"@ros2_lv/2/{zid}/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")
    talker = "8b20917502ee955ac4476e0266340d5c"
    assert (wire.entity_token(2, talker, 0, 10, wire.PUBLISHER, "/", "talker", "/chatter", STRING, STRING_HASH,
                              wire.QoS(depth=7))
            == f"@ros2_lv/2/{talker}/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,")
    server = "f9980ee0495eaafb3e38f0d19e2eae12"
    assert (wire.entity_token(2, server, 0, 10, wire.SERVICE, "/", "add_two_ints_server", "/add_two_ints",
                              "example_interfaces/srv/AddTwoInts", ADD_TWO_INTS_HASH, wire.SERVICE_QOS)
            == f"@ros2_lv/2/{server}/0/10/SS/%/%/add_two_ints_server/%add_two_ints/"
               f"example_interfaces::srv::dds_::AddTwoInts_/{ADD_TWO_INTS_HASH}/::,10:,:,:,,")


def test_a_namespace_is_mangled_in_tokens():
    token = wire.node_token(0, "ab", 3, "/robot1/arm", "planner")
    assert token == "@ros2_lv/0/ab/3/3/NN/%/%robot1%arm/planner"


@pytest.mark.parametrize("qos, text", [
    (wire.DEFAULT_QOS, "::,:,:,:,,"),
    (wire.QoS(reliability=wire.BEST_EFFORT, depth=5), "2::,5:,:,:,,"),
    (wire.QoS(durability=wire.TRANSIENT_LOCAL, depth=1), ":1:,1:,:,:,,"),
    (wire.QoS(history=wire.KEEP_ALL), "::2,:,:,:,,"),
    (wire.QoS(deadline=(1, 500), lifespan=(2, 0), lease=(3, 4)), "::,:1,500:2,0:,3,4"),
])
def test_qos_text_leaves_defaults_empty(qos, text):
    assert qos.text() == text


def test_the_attachment_is_33_bytes_and_reads_back():
    att = wire.Attachment(-3, 1_700_000_000_123_456_789, bytes(range(16)))
    data = att.pack()
    assert len(data) == wire.ATTACHMENT_SIZE == 33
    assert data[:8] == (-3).to_bytes(8, "little", signed=True) and data[16] == 16 and data[17:] == bytes(range(16))
    assert wire.unpack_attachment(data) == att


@pytest.mark.parametrize("data, words", [(None, "no attachment"), (b"", "no attachment"),
                                         (bytes(32), "Humble"), (bytes(40), "0.2.4"),
                                         (bytes(16) + b"\x08" + bytes(16), "GID length byte 8")])
def test_a_foreign_attachment_is_refused_with_the_reason(data, words):
    with pytest.raises(wire.WireError, match=words):
        wire.unpack_attachment(data)


@pytest.mark.parametrize("name, ns, node, full", [
    ("~/plan", "/", "collocate", "/collocate/plan"),
    ("~/plan", "/robot1", "collocate", "/robot1/collocate/plan"),
    ("~", "/", "collocate", "/collocate"),
    ("plan", "/", "collocate", "/plan"),
    ("plan", "robot1", "collocate", "/robot1/plan"),
    ("/abs/trajectory", "/robot1", "collocate", "/abs/trajectory"),
])
def test_names_resolve_by_ros2_rules(name, ns, node, full):
    assert wire.resolve_name(name, ns, node) == full


@pytest.mark.parametrize("name", ["", "a//b", "/a/", "1plan", "pl an", "~plan", "a/b-c"])
def test_a_name_that_is_not_a_ros_name_is_refused(name):
    with pytest.raises(wire.WireError, match="name"):
        wire.resolve_name(name, "/", "collocate")


def test_types_and_gids():
    assert wire.dds_type_name("trajectory_msgs/msg/JointTrajectory") == "trajectory_msgs::msg::dds_::JointTrajectory_"
    with pytest.raises(wire.WireError, match="pkg/msg/Name"):
        wire.dds_type_name("JointTrajectory")
    gid = wire.gid_of("@ros2_lv/0/ab/0/1/MP/%/%/n/%t/x::msg::dds_::T_/RIHS01_0/::,10:,:,:,,")
    assert len(gid) == 16 and gid == wire.gid_of("@ros2_lv/0/ab/0/1/MP/%/%/n/%t/x::msg::dds_::T_/RIHS01_0/::,10:,:,:,,")
    assert gid != wire.gid_of("@ros2_lv/0/ab/0/2/MP/%/%/n/%t/x::msg::dds_::T_/RIHS01_0/::,10:,:,:,,")
    assert wire.split_data_key("0/collocate/plan/T_/H") == ("0", "collocate/plan", "T_", "H")
    assert wire.split_data_key("0/x/y") is None
