"""LLM/VLM access for popddl, on any OpenAI-compatible endpoint (see ``docs/llm.md``).

``config``      settings from file, environment and arguments; the key held masked
``client``      :class:`~popddl.llm.client.LLMClient`: cache, retries, repair loop, accounting
``cache``       answers on disk keyed by model, messages, image hashes, schema, parameters
``accounting``  calls, cache hits, tokens and cost-equivalent tokens per stage
``images``      images as content parts; ``messages`` chat turns
``video``       frames per step from ``video_<camera>.mp4`` or a frame manifest
``prompts``     the prompt files in ``prompts/*.md`` and their templating
``stages``      the LLM learning backend (stages 1-2; ``inference``: stages 3, 5-7);
                ``recorded``: right answers from offline artifacts, and a run's cost
``problem``     problem inputs from an image and an instruction (section 5.1)
``planner``     the VLM-Planner decision step; ``coder``: pomdp_coder*'s programs;
                ``methods``: both baselines as bench methods (the bench finds them by
                name; this package imports ``learn`` and ``tabletop``, never ``bench``)
``testing``     :class:`~popddl.llm.testing.ReplayServer`, a local OpenAI-compatible server
``cli``         ``python -m popddl.llm`` (config, ping, learn, usage, frames)

Importing this package is cheap: ``openai`` and ``av`` load only when a request is sent or a
video is opened.
"""
