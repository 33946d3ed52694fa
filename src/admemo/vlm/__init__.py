"""Shared client for OpenAI-compatible chat endpoints (vLLM, SGLang, hosted APIs): :mod:`.client`
(config, retries, concurrency), :mod:`.messages` (text + image parts, JSON-schema formats),
:mod:`.cache` (disk cache by request hash), :mod:`.accounting` (tokens and cost),
:mod:`.structured` (JSON output: parse, schema check, regenerate), :mod:`.choice` (the option letter of a
multiple-choice reply). Used by the ``openai`` answerer
(:mod:`admemo.portability.openai_answerer`) and the ``openai`` curation annotator
(:mod:`admemo.curation.graph.annotators.openai`) and the all-way-stop filter of ``admemo data pai``
(:mod:`admemo.data.pai.vlm_filter`). See docs/vlm.md.

Nothing here imports ``openai`` until a :class:`VLMClient` is made.
"""

from admemo.vlm.accounting import Accounting, Prices, Usage
from admemo.vlm.cache import RequestCache, request_key
from admemo.vlm.choice import extract_letter
from admemo.vlm.client import Completion, EndpointError, MalformedReply, VLMClient, VLMConfig, parse_reply
from admemo.vlm.messages import content_parts, image_data_url, json_schema_format, system_message, user_message
from admemo.vlm.structured import InvalidOutput, complete_json, narrow, parse_json_output, schema_errors

__all__ = ["Accounting", "Prices", "Usage", "RequestCache", "request_key", "Completion", "EndpointError",
           "MalformedReply", "VLMClient", "VLMConfig", "parse_reply", "extract_letter", "content_parts", "image_data_url",
           "json_schema_format", "system_message", "user_message", "InvalidOutput", "complete_json",
           "narrow", "parse_json_output", "schema_errors"]
