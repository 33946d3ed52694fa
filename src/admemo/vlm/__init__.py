"""Shared client for OpenAI-compatible chat endpoints (vLLM, SGLang, hosted APIs): :mod:`.client`
(config, retries, concurrency), :mod:`.messages` (text + image parts, JSON-schema formats),
:mod:`.cache` (disk cache by request hash), :mod:`.accounting` (tokens and cost),
:mod:`.structured` (JSON output: parse, schema check, regenerate). Used by the ``openai`` answerer
(:mod:`admemo.portability.openai_answerer`) and the ``openai`` curation annotator
(:mod:`admemo.curation.graph.annotators.openai`). See docs/vlm.md.

Nothing here imports ``openai`` until a :class:`VLMClient` is made.
"""

from admemo.vlm.accounting import Accounting, Prices, Usage
from admemo.vlm.cache import RequestCache, request_key
from admemo.vlm.client import Completion, EndpointError, MalformedReply, VLMClient, VLMConfig, parse_reply
from admemo.vlm.messages import content_parts, image_data_url, json_schema_format, system_message, user_message
from admemo.vlm.structured import InvalidOutput, complete_json, narrow, parse_json_output, schema_errors

__all__ = ["Accounting", "Prices", "Usage", "RequestCache", "request_key", "Completion", "EndpointError",
           "MalformedReply", "VLMClient", "VLMConfig", "parse_reply", "content_parts", "image_data_url",
           "json_schema_format", "system_message", "user_message", "InvalidOutput", "complete_json",
           "narrow", "parse_json_output", "schema_errors"]
