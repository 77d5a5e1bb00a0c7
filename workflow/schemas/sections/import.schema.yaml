# Section `import`: recordings in CSV files turned into ROS 2 bags
# results/import/<name>.mcap by the rule import_csv (carfuse.logs.csv_import, whose
# module docstring is the reference; it re-validates with messages naming the file).
type: object
additionalProperties: false
description: recorded logs to import (CSV -> MCAP), one entry per output bag
properties:
  csv:
    type: object
    description: import name -> spec; the output is results/import/<name>.mcap
    propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [files]
      properties:
        description: {type: string}
        subdir: {type: string, description: "folder of the files under data_dir"}
        crop_s:
          type: array
          description: "keep [start, end] s after the recording's first stamp"
          items: {type: number, minimum: 0}
          minItems: 2
          maxItems: 2
        still:
          type: object
          description: keep only the longest segment where |signal| <= max_abs (the vehicle at rest)
          additionalProperties: false
          required: [signal, max_abs]
          properties:
            signal: {type: string}
            max_abs: {type: number, exclusiveMinimum: 0}
            min_duration_s: {type: number, exclusiveMinimum: 0}
            margin_s: {type: number, minimum: 0}
        align_heading:
          type: object
          description: add a constant to a heading so it starts on its reference (initial alignment)
          additionalProperties: false
          required: [signal, reference]
          properties:
            signal: {type: string}
            reference: {type: string}
            window_s: {type: number, exclusiveMinimum: 0}
        resample:
          type: object
          description: every topic on one uniform grid k*dt from the log's start
          additionalProperties: false
          required: [dt]
          properties:
            dt: {type: number, exclusiveMinimum: 0}
            method: {enum: [linear, zoh, nearest]}
            max_gap_s: {type: [number, "null"], exclusiveMinimum: 0}
        files:
          type: object
          minProperties: 1
          additionalProperties:
            type: object
            additionalProperties: false
            required: [path, time, signals]
            properties:
              path: {type: string, minLength: 1, description: "relative to data_dir/subdir"}
              delimiter: {type: string, minLength: 1, maxLength: 1}
              time:
                description: "{sec, nsec} integer columns, {seconds[, scale]} or {nanoseconds}"
                oneOf:
                  - type: object
                    additionalProperties: false
                    required: [sec, nsec]
                    properties: {sec: {type: string}, nsec: {type: string}}
                  - type: object
                    additionalProperties: false
                    required: [seconds]
                    properties:
                      seconds: {type: string}
                      scale: {type: number, exclusiveMinimum: 0}
                  - type: object
                    additionalProperties: false
                    required: [nanoseconds]
                    properties: {nanoseconds: {type: string}}
              signals:
                type: object
                minProperties: 1
                propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
                additionalProperties:
                  type: object
                  additionalProperties: false
                  properties:
                    column: {type: string}
                    quaternion:
                      type: array
                      items: {type: string}
                      minItems: 4
                      maxItems: 4
                    multiply_by: {type: string}
                    sign_of: {type: string}
                    divide_by_vehicle: {type: string, description: "a key of config vehicle, e.g. r"}
                    scale: {type: number, not: {const: 0}}
                    offset: {type: number}
                    unit: {type: string}
                    raw_unit: {type: string}
                  oneOf:
                    - required: [column]
                    - required: [quaternion]
