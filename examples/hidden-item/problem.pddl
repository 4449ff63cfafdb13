; The key is in box-b; the agent believes box-a is a little more likely.
(define (problem find-the-key)
  (:domain hidden-item)
  (:objects
    key - item
    box-a box-b - container
  )
  (:init
    (in key box-b)
  )
  (:init-belief
    (joint 0.6 (and (in key box-a) (not (in key box-b))))
    (joint 0.4 (and (not (in key box-a)) (in key box-b)))
    (not (open box-a))
    (not (open box-b))
  )
  (:goal (holding key))
  (:goal-reward 50)
  (:metric maximize (total-reward))
)
