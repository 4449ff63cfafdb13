"""LLM/VLM access for popddl: an OpenAI-compatible client with a disk cache, accounting,
prompt files, and image/video input. Import the submodules you need; nothing heavy
(``openai``, ``av``) is imported until a client or a video reader is used."""
