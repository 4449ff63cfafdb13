"""LLM client figures: loopback round trips, cache hits, video frame sampling."""

from popddl.llm.benchmark import main

if __name__ == "__main__":
    main()
