"""Statistics of a generated dataset: ``pctp-sumo stats``'s datasheet and the impossible-step check
(``pctp_sumo.stats.datasheet``). Above the data reader, which it reads any AV2-layout data through."""
