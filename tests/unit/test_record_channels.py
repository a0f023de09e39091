"""Channels, their schemas, the CAN frame form and the metadata helpers."""

from __future__ import annotations

import hashlib
import json

import jsonschema
import pytest

import hfmcd
from hfmcd.errors import ParameterError
from hfmcd.record.channels import CHANNELS, can_frame_object
from hfmcd.record.metadata import check_metadata, standard_metadata
from hfmcd.types import RxStatus


def test_the_eight_channels_of_the_issue() -> None:
    assert set(CHANNELS) == {"/can/rx", "/can/tx", "/tick", "/state", "/command", "/safety", "/params", "/loop"}
    for topic, spec in CHANNELS.items():
        assert spec.topic == topic
        assert spec.schema_name.startswith("hfmcd.")


@pytest.mark.parametrize("topic", sorted(CHANNELS))
def test_every_schema_is_a_valid_json_schema(topic: str) -> None:
    spec = CHANNELS[topic]
    jsonschema.Draft202012Validator.check_schema(spec.json_schema)
    assert json.loads(spec.schema_bytes()) == spec.json_schema


def test_can_frame_object_is_foxglove_friendly_and_valid() -> None:
    obj = can_frame_object(123, {"arbitration_id": 0x101, "data": b"\x00\xab", "status": RxStatus.CRC_ERROR})
    assert obj == {
        "t_ns": 123,
        "arbitration_id": 0x101,
        "data": "00ab",
        "dlc": 2,
        "is_error": False,
        "is_extended_id": False,
        "is_remote": False,
        "is_fd": False,
        "status": "CRC_ERROR",
    }
    jsonschema.validate(obj, CHANNELS["/can/rx"].json_schema)


def test_can_frame_tuple_form_gives_the_same_object() -> None:
    as_dict = can_frame_object(9, {"arbitration_id": 0x20, "data": b"\x01", "status": RxStatus.REPEATED})
    assert can_frame_object(9, (0x20, b"\x01", RxStatus.REPEATED)) == as_dict
    assert can_frame_object(9, (0x20, b"\x01")) == {k: v for k, v in as_dict.items() if k != "status"}
    with pytest.raises(ValueError, match="arbitration_id, data"):
        can_frame_object(9, (0x20,))


def test_can_frame_status_may_be_given_as_value_or_name() -> None:
    assert can_frame_object(0, {"arbitration_id": 1, "data": b"", "status": 2})["status"] == "WRONG_SEQUENCE"
    assert can_frame_object(0, {"arbitration_id": 1, "data": b"", "status": "OK"})["status"] == "OK"


def test_can_frame_errors_name_the_key() -> None:
    with pytest.raises(ValueError, match="unknown CAN frame key"):
        can_frame_object(0, {"arbitration_id": 1, "data": b"", "payload": b""})
    with pytest.raises(ValueError, match="without 'data'"):
        can_frame_object(0, {"arbitration_id": 1})
    with pytest.raises(ValueError, match="not an RxStatus name"):
        can_frame_object(0, {"arbitration_id": 1, "data": b"", "status": "FINE"})


def test_standard_metadata_holds_dbc_text_hash_params_and_version() -> None:
    meta = standard_metadata(dbc_text="VERSION \"1\"\n", dbc_name="hfmc.dbc", params={"b": 2.5, "a": [1]})
    assert meta["dbc"]["text"] == "VERSION \"1\"\n"
    assert meta["dbc"]["sha256"] == hashlib.sha256(b"VERSION \"1\"\n").hexdigest()
    assert json.loads(meta["params"]["json"]) == {"a": [1], "b": 2.5}
    assert meta["hfmcd"]["version"]
    assert meta["hfmcd"]["build"] == hfmcd.BUILD
    assert check_metadata(meta) == meta


def test_check_metadata_names_the_bad_entry() -> None:
    with pytest.raises(ParameterError, match=r"metadata\['dbc'\]\['size'\]"):
        check_metadata({"dbc": {"size": 3}})  # type: ignore[dict-item]
    with pytest.raises(ParameterError, match="written by the recorder"):
        check_metadata({"record": {}})
