# Real HDR environment maps used by tests, benchmarks and sweeps.
# They are not in this repository: set ENVSTRATA_DATA to the folder that holds
# `envmaps/` (CI: ../shared/data), or download each file from its source page.
# pipeline.core.data.resolve(name) finds a file here and checks its sha256.
maps:
  - name: adams_place_bridge
    file: envmaps/polyhaven_1k/adams_place_bridge_1k.hdr
    resolution: [1024, 512]
    sha256: e22680cba60d72572eb6dd4e3506121d25baa0c5d0b341e2d42f7c9e2c76d095
    licence: CC0-1.0
    source: https://polyhaven.com/a/adams_place_bridge
    kind: indoor, glass atrium
  - name: empty_warehouse_01
    file: envmaps/polyhaven_1k/empty_warehouse_01_1k.hdr
    resolution: [1024, 512]
    sha256: 9b3d611cadc32c3a0c7e084ce5611c0650293881c4a041e7fa13748fe0dc6451
    licence: CC0-1.0
    source: https://polyhaven.com/a/empty_warehouse_01
    kind: indoor, many ceiling lamps
  - name: forest_slope
    file: envmaps/polyhaven_1k/forest_slope_1k.hdr
    resolution: [1024, 512]
    sha256: 926a6bb81897919b2924f42407162b8d54be91eab2da3fe7fe19daf308cfa09a
    licence: CC0-1.0
    source: https://polyhaven.com/a/forest_slope
    kind: outdoor, overcast forest
  - name: immenstadter_horn
    file: envmaps/polyhaven_1k/immenstadter_horn_1k.hdr
    resolution: [1024, 512]
    sha256: 799dd5a7b4b8db725b7d998bfa5fa7077bddb3e87e92d1ac04962309e87ee21c
    licence: CC0-1.0
    source: https://polyhaven.com/a/immenstadter_horn
    kind: outdoor, cloudy sun
  - name: lebombo
    file: envmaps/polyhaven_1k/lebombo_1k.hdr
    resolution: [1024, 512]
    sha256: a02c9615adeba91a753c3e4737c3ce7a719273df822eeaa85d24982bd43c9ecb
    licence: CC0-1.0
    source: https://polyhaven.com/a/lebombo
    kind: indoor, window light
  - name: rooitou_park
    file: envmaps/polyhaven_1k/rooitou_park_1k.hdr
    resolution: [1024, 512]
    sha256: af15cb5ca49de469e2ee74fcb6622cb32b36e3f9ee95504fc762d9c3d62c5163
    licence: CC0-1.0
    source: https://polyhaven.com/a/rooitou_park
    kind: outdoor, clear sun
  - name: studio_small_03
    file: envmaps/polyhaven_1k/studio_small_03_1k.hdr
    resolution: [1024, 512]
    sha256: 29267a4aa8c10de26cae758e4e3c4daadde88673798666ad657724bab7224a35
    licence: CC0-1.0
    source: https://polyhaven.com/a/studio_small_03
    kind: studio, softbox + black
  - name: venice_sunset
    file: envmaps/polyhaven_1k/venice_sunset_1k.hdr
    resolution: [1024, 512]
    sha256: 0e72ed46b5316cb5fb67fc81ff85b024a09146fd89ef3811a8d2299647ada118
    licence: CC0-1.0
    source: https://polyhaven.com/a/venice_sunset
    kind: outdoor, low sun
  - name: ennis
    file: envmaps/probes_256/ennis.hdr
    resolution: [256, 128]
    sha256: a1e97f4e930d4cff2ec7f944238a06ac57bf01686c02e986b4521d1179f77ebb
    licence: free for research use (Paul Debevec, USC ICT light probe gallery)
    source: https://vgl.ict.usc.edu/Data/HighResProbes/
    kind: classic light probe, resampled to lat-long
  - name: grace
    file: envmaps/probes_256/grace.hdr
    resolution: [256, 128]
    sha256: 14abacf9522a7a1731b9d6396898059430a3bef6bac0a14f6acbce5cbb9c73cd
    licence: free for research use (Paul Debevec, light probe image gallery)
    source: https://www.pauldebevec.com/Probes/
    kind: classic light probe, resampled to lat-long
  - name: pisa
    file: envmaps/probes_256/pisa.hdr
    resolution: [256, 128]
    sha256: 884b223a294bbd305c9de171716317274df07892ac0f3b8ddfad3034531b06a8
    licence: free for research use (Paul Debevec, USC ICT light probe gallery)
    source: https://vgl.ict.usc.edu/Data/HighResProbes/
    kind: classic light probe, resampled to lat-long
  - name: uffizi
    file: envmaps/probes_256/uffizi.hdr
    resolution: [256, 128]
    sha256: 867958d06c7fe5cb0f7edf907c3e7fa906d1189961588c50b746b6b070b600d2
    licence: free for research use (Paul Debevec, light probe image gallery)
    source: https://www.pauldebevec.com/Probes/
    kind: classic light probe, resampled to lat-long
  - name: wells
    file: envmaps/probes_256/wells.hdr
    resolution: [256, 128]
    sha256: 7a3473a7ab14329afcea13ed88a8d68adcde874867eab89c75e373a8f27bcf88
    licence: free for research use (Bernhard Vogl, light probes)
    source: http://dativ.at/lightprobes/
    kind: classic light probe, resampled to lat-long
